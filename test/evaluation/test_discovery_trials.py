# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Experiment B with the robot turning at each stop: the stops, their headings and what the camera sees."""

from pathlib import Path

import numpy as np

from dynarray_ros.acoustics.stop_turns import StopTurns, StopTurnSettings
from dynarray_ros.core.array_config import load_array_config
from dynarray_ros.evaluation.discovery_trials import make_discovery_trial, turning_trial
from dynarray_ros.evaluation.experiments import CameraRig

ARRAY = Path(__file__).resolve().parents[2] / 'config' / 'array.yaml'


def test_turning_trial_records_each_stop_at_two_headings_and_sees_what_each_heading_shows():
    config = load_array_config(str(ARRAY))
    rig = CameraRig(config, seed=0)
    trial = make_discovery_trial(0, config, rig=rig)
    assert turning_trial(trial, StopTurns(), rig) is trial
    turned = turning_trial(trial, StopTurns(StopTurnSettings(headings=2)), rig)
    scene = turned.scene
    assert scene.n_locations == 2 * trial.scene.n_locations
    assert scene.packets_per_location * 2 == trial.scene.packets_per_location
    np.testing.assert_allclose(scene.robot_poses[::2], trial.scene.robot_poses, atol=1e-12)
    # the arrival headings see what the trial's stops saw; every heading's view is the rig's
    assert turned.in_view[::2] == trial.in_view
    for k in range(scene.n_locations):
        assert turned.in_view[k] == rig.in_view(scene.robot_pose(k), trial.markers)
    assert turned.markers is trial.markers
