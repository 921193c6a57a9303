# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
What a fusion node does with each decoded ``audio`` packet before queueing it: check, report, trim.

The packet's stamp is checked against the stream (``audio.stream_health``: gaps, overlaps, duplicates,
stamps going backwards, sample-rate mismatch); unknown fields, missing and unusable microphones are
reported; only the usable channels go on. A refused packet's stamp still tells the stream check where the
stream is, when its width is plausible, so the next packet is no false gap. Reports go to a
``core.diagnostics.Diagnostics`` (values, counters) and to ``warn(key, message)`` (the node's throttled,
counted warning).
"""

from typing import Callable, List, Optional, Tuple

import numpy as np

from dynarray_ros.audio.stream_health import AudioStreamMonitor

#: widths (samples) beyond which a refused packet's stamp is not trusted for the stream check either
MAX_PACKET_SAMPLES = 1 << 20
#: stream_health event kind -> warning key (diagnostics counter)
STREAM_COUNTERS = {'gap': 'audio gaps', 'overlap': 'overlapping packets', 'duplicate': 'duplicate stamps',
                   'backwards': 'stamps backwards', 'ahead': 'stamps ahead', 'resync': 'stream resyncs',
                   'rate_mismatch': 'sample rate mismatches'}


class PacketIntake:
    """
    Checks decoded packets against the stream and keeps their usable channels (module docstring).

    Parameters
    ----------
    stream : audio.stream_health.AudioStreamMonitor
        The stream check (its state spans packets).
    diag : core.diagnostics.Diagnostics
        Where values and counters go.
    warn : callable(key, message)
        The node's warning.

    """

    def __init__(self, stream: AudioStreamMonitor, diag, warn: Callable[[str, str], None]):
        self.stream = stream
        self.diag = diag
        self.warn = warn

    def received(self, arrival: float):
        """Count a packet received at wall ``arrival`` (monotonic s), before it is decoded."""
        self.diag.tick('audio packets', arrival)
        self.diag.count('audio packets received')

    def oversize(self, stamp: float, width: int, nbytes: int, limit: int) -> bool:
        """Refuse (report, True) a packet of ``nbytes`` data bytes above ``limit``, before it is decoded."""
        if nbytes <= limit:
            return False
        self.refused(stamp, width, f'{nbytes} bytes of data, more than max_packet_bytes ({limit})')
        return True

    def refused(self, stamp: float, width: int, reason: str):
        """Report a packet that could not be decoded (``reason``) and keep the stream check in step."""
        self.warn('bad audio packets', f'audio packet refused: {reason}')
        if 0 < width <= MAX_PACKET_SAMPLES:
            self.stream.check(stamp, width)

    def accept(self, stamp: float, packet) -> Optional[Tuple[np.ndarray, List[str]]]:
        """
        Check a decoded packet (``audio.audio_packet.DecodedPacket``) stamped ``stamp`` s.

        Returns ``(frames (n_usable, n_samples), names)`` of its usable channels, or None when the stream
        check refuses it.
        """
        if not self._check_timing(stamp, packet.frames.shape[1]):
            return None
        if packet.ignored_fields:
            self.warn('unknown channel names', 'audio packet: fields not in the array file: '
                      + ', '.join(packet.ignored_fields))
        if packet.missing_names:
            self.diag.count('packets missing microphones')
        if not np.all(packet.usable):
            self.warn('unusable channels', 'audio packet: channels left out: ' + '; '.join(
                p for p in packet.problems() if not p.startswith(('fields not', 'microphones missing'))))
        keep = np.flatnonzero(packet.usable)
        return packet.frames[keep], [packet.names[i] for i in keep]

    def _check_timing(self, stamp, n_samples):
        event = self.stream.check(stamp, n_samples)
        if event.measured_rate is not None:
            self.diag.set_value('sample rate from stamps (Hz)', float(event.measured_rate))
        if event.kind == 'ok':
            return True
        self.warn(STREAM_COUNTERS[event.kind], event.message)
        if event.dropped:
            self.diag.count('packets missed (estimated)', event.dropped)
        return event.use
