# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""vision.localization_report: the tracks published, the id warnings and the track events of a result."""

from types import SimpleNamespace

from dynarray_ros.vision.localization_report import event_report, id_warnings, published_tracks
from dynarray_ros.vision.mic_localization import ImageResult
from dynarray_ros.vision.mic_tracking import TrackEvent


def test_only_tracks_updated_and_located_in_the_image_are_published():
    ta, tb = SimpleNamespace(channel=2), SimpleNamespace(channel=3)
    result = ImageResult(1.0, located=[SimpleNamespace(name='b'), SimpleNamespace(name='a'),
                                       SimpleNamespace(name='c')],
                         tracks={'a': ta, 'b': tb, 'c': None, 'd': SimpleNamespace(channel=4)})
    assert published_tracks(result) == [('a', ta), ('b', tb)]
    assert published_tracks(ImageResult(1.0)) == []


def test_bad_marker_ids_give_one_warning_per_kind():
    assert id_warnings(ImageResult(1.0)) == []
    warnings = id_warnings(ImageResult(1.0, unknown_ids=[7, 9], duplicate_ids=[3]))
    assert warnings == [('unknown marker ids', 'markers not in the array file (ignored): 7, 9'),
                        ('duplicate marker ids', 'marker ids seen more than once in one image (ambiguous, '
                         'not used): 3')]


def test_events_give_deletes_for_lost_microphones_with_a_channel_and_one_note_each():
    events = [TrackEvent('new', 'a', 1.0), TrackEvent('lost', 'b', 2.0), TrackEvent('lost', 'x', 2.0),
              TrackEvent('moved', 'a', 3.0), TrackEvent('fused', 'a', 3.5)]
    report = event_report(events, {'a': 2, 'b': 3})
    assert report.lost == [('b', 3)]
    assert report.notes == [('microphones new', 'microphone a: new'),
                            ('microphones lost', 'microphone b lost (not seen for tracker.mic_timeout_s)'),
                            ('microphones moved', 'microphone a: moved')]
    assert event_report([], {}).lost == [] and event_report([], {}).notes == []
