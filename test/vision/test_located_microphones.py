# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""vision.located_microphones: the tracker's microphones at an image stamp, full covariance and age."""

import numpy as np
import pytest

from dynarray_ros.vision.located_microphones import located_microphones
from dynarray_ros.vision.mic_tracking import MicrophoneTracker, TrackerSettings


def test_every_track_with_its_predicted_covariance_and_age():
    settings = TrackerSettings()
    tracker = MicrophoneTracker(settings, channels={'wireless_a': 2, 'wireless_b': 3})
    cov = np.array([[4e-4, 1e-4, 0.0], [1e-4, 1e-4, 0.0], [0.0, 0.0, 9e-6]])
    tracker.observe('wireless_a', 10.0, [1.0, 0.5, 0.8], cov)
    tracker.observe('wireless_b', 10.4, [-1.0, 1.0, 0.4], cov * 4)
    rows = located_microphones(tracker, 10.5)
    assert [(r.name, r.channel) for r in rows] == [('wireless_a', 2), ('wireless_b', 3)]
    assert rows[0].age == pytest.approx(0.5) and rows[1].age == pytest.approx(0.1)
    grown = tracker.tracks['wireless_a'].covariance + np.eye(3) * settings.process_noise ** 2 * 0.5
    np.testing.assert_allclose(rows[0].covariance, grown)
    assert rows[0].covariance[0, 1] != 0.0          # the full covariance, not an isotropic sigma
    np.testing.assert_allclose(rows[1].position, [-1.0, 1.0, 0.4])
    late = tracker.mic_timeout_s + 11.0
    assert located_microphones(tracker, late) == []   # expired
