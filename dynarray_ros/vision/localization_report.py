# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
What a node reports of the microphone localisation: microphones to publish, id warnings, track events.

From one `vision.mic_localization.ImageResult`: the tracks to publish for the image (updated by it and
located in it: a track the tracker kept without this sighting is not re-published), and a warning per
kind of bad marker id (not in the array file; seen twice in the image). From the tracker's events: the
microphones lost (a DELETE each, when their channel is known) and, per event, the diagnostics counter and
the log line. Plain data in, plain data out: the node turns them into messages, warnings and logs.
"""

from dataclasses import dataclass, field
from typing import Dict, Iterable, List, Tuple


def published_tracks(result) -> List[Tuple[str, object]]:
    """``(name, MicrophoneTrack)`` of the tracks ``result`` updated and located, in its order."""
    located = {x.name for x in result.located}
    return [(name, track) for name, track in result.tracks.items() if name in located and track is not None]


def id_warnings(result) -> List[Tuple[str, str]]:
    """``(warning key, message)`` for the unknown and for the duplicate marker ids of ``result``."""
    out = []
    if result.unknown_ids:
        out.append(('unknown marker ids', 'markers not in the array file (ignored): '
                    + ', '.join(str(i) for i in result.unknown_ids)))
    if result.duplicate_ids:
        out.append(('duplicate marker ids', 'marker ids seen more than once in one image (ambiguous, not '
                    'used): ' + ', '.join(str(i) for i in result.duplicate_ids)))
    return out


@dataclass
class EventReport:
    """
    What a node does with a list of track events.

    Attributes
    ----------
    lost : list of (name, channel)
        Microphones lost whose channel is known: a DELETE each.
    notes : list of (counter, log line)
        Per reported event, oldest first: the diagnostics counter to add 1 to and the line to log.

    """

    lost: List[Tuple[str, int]] = field(default_factory=list)
    notes: List[Tuple[str, str]] = field(default_factory=list)


def event_report(events: Iterable, channels: Dict[str, int]) -> EventReport:
    """
    Report ``events`` (``TrackEvent``: kind 'new', 'moved' or 'lost', name) with ``channels`` name -> channel.

    A 'lost' event of a microphone without a channel is not reported; other kinds are ignored.
    """
    report = EventReport()
    for ev in events:
        channel = channels.get(ev.name)
        if ev.kind == 'lost' and channel is not None:
            report.lost.append((ev.name, channel))
            report.notes.append(('microphones lost', f'microphone {ev.name} lost (not seen for '
                                 'tracker.mic_timeout_s)'))
        elif ev.kind in ('new', 'moved'):
            report.notes.append((f'microphones {ev.kind}', f'microphone {ev.name}: {ev.kind}'))
    return report
