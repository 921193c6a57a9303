# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Issue 2's headline accuracy: simulated reverberant scenes, robot plus wireless microphones.

Scenes 0..9 of ``scenes.random_scene`` (seeds fixed in advance): RT60 0.3-0.5 s, diffuse ambient noise,
SNR 10 dB at the microphones, 2 robot microphones 0.3 m apart plus 2 wireless microphones within 3 m of the
robot, 4 robot locations with 10 packets of 2048 samples at 11025 Hz each, microphone positions known.
``bench/accuracy.py`` runs the same scenes and more, and further conditions.
"""

import numpy as np
import pytest

from dynarray_ros.evaluation import scenes

SEEDS = range(10)


@pytest.fixture(scope='module')
def errors():
    wireless, robot = [], []
    for seed in SEEDS:
        scene = scenes.random_scene(seed)
        rec = scenes.record_scene(scene)
        wireless.append(scenes.localize_scene(scene, rec, use_wireless=True).error)
        robot.append(scenes.localize_scene(scene, rec, use_wireless=False).error)
        print('scene %d: 3D error %.3f m with the wireless microphones, %.3f m robot only'
              % (seed, wireless[-1], robot[-1]))
    print('mean 3D error over %d scenes: %.3f m with the wireless microphones (paper 0.25 m), '
          '%.3f m robot only (paper 0.53 m)' % (len(SEEDS), np.mean(wireless), np.mean(robot)))
    return np.array(wireless), np.array(robot)


@pytest.mark.slow
def test_mean_error_with_wireless_microphones_is_within_15_cm(errors):
    wireless, _ = errors
    assert np.all(np.isfinite(wireless)), 'a scene produced no source estimate'
    # measured: 0.027 m with the sub-cell refinement on 4 x 4 x 4 points per cell searching beside the
    # clusters (refine_sources; 0.028 m with 3 x 3 x 3, 0.033 m confined to the clusters' cells, the robot
    # alone 0.665 / 0.658 / 0.690 m); 0.128 m with the weighted centroid (scene 7, a source 4-5 m from all
    # microphones at RT60 0.48 s, 0.9 m off with it, 0.008 m refined); before the span-bias correction of
    # spatial_likelihood 0.31 m
    assert wireless.mean() <= 0.15


@pytest.mark.slow
def test_most_scenes_are_localized_within_15_cm(errors):
    wireless, _ = errors
    # the typical accuracy, beside the mean target above that a gross failure can spoil
    assert np.median(wireless) <= 0.15
    assert np.sum(wireless <= 0.15) >= 8


@pytest.mark.slow
def test_robot_microphones_alone_are_clearly_worse(errors):
    wireless, robot = errors
    assert np.all(np.isfinite(robot)), 'a robot-only run produced no source estimate'
    # the two robot microphones see mainly a direction per location: a longer baseline localizes better
    assert robot.mean() > 2 * wireless.mean()
    assert np.median(robot) > 2 * np.median(wireless)
