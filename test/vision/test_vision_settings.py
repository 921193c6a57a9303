# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""The camera path's settings dataclasses: defaults, ranges, and the array file's ``tuning`` sections."""

from dataclasses import FrozenInstanceError
import math

import numpy as np
import pytest

from dynarray_ros.core.array_config import ArrayConfigError, parse_array_config, TUNING_SECTIONS
from dynarray_ros.core.tunables import settings_from_mapping, settings_with, tunables_of, TunableError
from dynarray_ros.vision.fiducial_detection import DetectorSettings
from dynarray_ros.vision.marker_pose import MarkerPoseSettings
from dynarray_ros.vision.mic_localization import MicLocalizer
from dynarray_ros.vision.mic_tracking import MicrophoneTracker, TrackerSettings

SETTINGS = (DetectorSettings, MarkerPoseSettings, TrackerSettings)
ARRAY = {
    'sample_rate': 11025, 'packet_samples': 2048, 'speed_of_sound': 343.0,
    'frames': {'world': 'odom', 'base': 'base_link'},
    'camera': {'frame': 'camera_optical', 'position': [0.10, 0.0, 1.05],
               'orientation': [-0.5, 0.5, -0.5, 0.5]},
    'fiducials': {'dictionary': 'DICT_4X4_50', 'size': 0.12},
    'microphones': [
        {'name': 'robot_left', 'channel': 0, 'mount': 'robot', 'position': [0.0, 0.15, 1.2]},
        {'name': 'wireless_a', 'channel': 2, 'mount': 'fiducial', 'fiducial_id': 7,
         'offset': [0.0, -0.1, 0.0]},
    ],
    'grid': {'min': [-3.0, -3.0, 0.0], 'max': [3.0, 3.0, 3.0], 'resolution': 0.1},
}


def config_with(tuning):
    return parse_array_config(dict(ARRAY, tuning=tuning))


@pytest.mark.parametrize('cls', SETTINGS)
def test_every_field_is_a_documented_tunable_whose_default_is_in_range(cls):
    assert cls.SECTION in TUNING_SECTIONS
    fields = tunables_of(cls)
    assert fields
    for name, default, meta in fields:
        assert meta.doc and meta.start_only, name
        values = default if isinstance(default, tuple) else (default,)
        for v in values:
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                assert (meta.lo is None or v >= meta.lo) and (meta.hi is None or v <= meta.hi), name
    # the defaults pass their own range checks, and the dataclass is frozen
    assert settings_from_mapping(cls, {}, cls.SECTION) == cls()
    with pytest.raises(FrozenInstanceError):
        setattr(cls(), fields[0][0], fields[0][1])


def test_defaults_are_the_measured_values():
    d = DetectorSettings()
    assert (d.corner_refinement, d.adaptive_thresh_win_size_min, d.adaptive_thresh_win_size_max,
            d.perspective_remove_pixel_per_cell, d.error_correction_rate, d.model_refine_max_side_px,
            d.camera_gamma, d.edge_offset_px) == ('edge', 3, 23, 8, 0.6, 80.0, 1.0, 0.0)
    assert MarkerPoseSettings() == MarkerPoseSettings(corner_sigma_px=0.3, focal_rel_std=0.002,
                                                      principal_point_std_px=(0.5, 0.5))
    t = TrackerSettings()
    assert (t.mic_timeout_s, t.gate_sigma, t.move_confirm, t.process_noise, t.min_sigma) == \
        (2.0, 4.0, 3, 0.002, 0.001)


@pytest.mark.parametrize('make, message', [
    (lambda: MarkerPoseSettings(principal_point_std_px=(0.5, -1.0)),
     r'^principal_point_std_px\[1\]: -1 is outside 0 \.\. 200 px$'),
    (lambda: MarkerPoseSettings(principal_point_std_px=(0.5, 0.5, 0.5)),
     '^principal_point_std_px: must be a list of 2'),
    (lambda: MarkerPoseSettings(corner_sigma_px=0.0), r'^corner_sigma_px: 0 is outside 0\.01 \.\. 20 px$'),
    (lambda: MarkerPoseSettings(focal_rel_std=0.5), r'^focal_rel_std: 0\.5 is outside 0 \.\. 0\.499999$'),
    (lambda: TrackerSettings(gate_sigma=0.0), r'^gate_sigma: 0 is outside 1e-06 \.\. 100 sigmas$'),
    (lambda: TrackerSettings(move_confirm=2.5), '^move_confirm: must be an integer'),
    (lambda: DetectorSettings(min_marker_perimeter_rate=0.0),
     '^min_marker_perimeter_rate: 0 is outside 1e-06'),
    (lambda: DetectorSettings(polygonal_approx_accuracy_rate=0.0),
     '^polygonal_approx_accuracy_rate: 0 is outside 1e-06'),
    (lambda: DetectorSettings(corner_refinement='magic'), '^corner_refinement: must be one of none, '),
    (lambda: DetectorSettings(camera_gamma=float('inf')), '^camera_gamma: must be finite'),
])
def test_a_value_outside_its_declaration_is_refused_on_construction(make, message):
    with pytest.raises(TunableError, match=message):
        make()


def test_relations_between_fields_are_checked_on_construction():
    with pytest.raises(ValueError, match='^adaptive_thresh_win_size_max must be >= '
                                         'adaptive_thresh_win_size_min, got 5 < 23'):
        DetectorSettings(adaptive_thresh_win_size_min=23, adaptive_thresh_win_size_max=5)
    with pytest.raises(ValueError, match='^max_marker_perimeter_rate must be above '
                                         'min_marker_perimeter_rate, got 0.4 <= 0.5'):
        DetectorSettings(min_marker_perimeter_rate=0.5, max_marker_perimeter_rate=0.4)
    # one principal-point sigma stands for cx and cy; numbers are stored as float / int
    for one in (0.75, [0.75], np.array([0.75]), np.float32(0.75)):
        assert MarkerPoseSettings(principal_point_std_px=one).principal_point_std_px == (0.75, 0.75)
    pair = MarkerPoseSettings(principal_point_std_px=np.array([0.25, 0.5])).principal_point_std_px
    assert pair == (0.25, 0.5) and all(type(v) is float for v in pair)
    t = TrackerSettings(gate_sigma=5, mic_timeout_s=3, move_confirm=np.int64(4))
    assert isinstance(t.gate_sigma, float) and isinstance(t.mic_timeout_s, float)
    assert type(t.move_confirm) is int and t.move_confirm == 4
    # settings_with checks the range and names the key; the relation checks run on the result
    with pytest.raises(TunableError, match=r'tracker\.move_confirm: 0 is outside 1 \.\. 100'):
        settings_with(TrackerSettings(), {'move_confirm': 0}, 'tracker')
    with pytest.raises(TunableError, match=r'detector\.corner_refinement: must be one of'):
        settings_with(DetectorSettings(), {'corner_refinement': 'magic'}, 'detector')
    with pytest.raises(TunableError, match='adaptive_thresh_win_size_max must be >='):
        settings_with(DetectorSettings(), {'adaptive_thresh_win_size_max': 3,
                                           'adaptive_thresh_win_size_min': 5}, 'detector')


def test_array_file_tuning_reaches_the_localizer_stages():
    cfg = config_with({'detector': {'camera_gamma': 2.2, 'edge_offset_px': 0.1},
                       'marker_pose': {'corner_sigma_px': 0.5, 'principal_point_std_px': [0.3, 0.4]},
                       'tracker': {'move_confirm': 5, 'mic_timeout_s': 7}})
    loc = MicLocalizer(cfg)
    assert loc.detector.settings.camera_gamma == 2.2 and loc.detector.settings.edge_offset_px == 0.1
    assert loc.pose_settings.corner_sigma_px == 0.5
    assert loc.pose_settings.principal_point_std_px == (0.3, 0.4)
    assert loc.tracker.settings.move_confirm == 5 and loc.tracker.mic_timeout_s == 7.0
    assert loc.tracker.channels == {'wireless_a': 2}
    # an explicit settings object wins over the file
    loc = MicLocalizer(cfg, tracker=TrackerSettings(mic_timeout_s=1.5))
    assert loc.tracker.mic_timeout_s == 1.5 and loc.detector.settings.camera_gamma == 2.2
    # no tuning section: the defaults
    plain = MicLocalizer(parse_array_config(ARRAY))
    assert (plain.detector.settings, plain.pose_settings, plain.tracker.settings) == \
        (DetectorSettings(), MarkerPoseSettings(), TrackerSettings())


def test_array_file_errors_name_the_key():
    with pytest.raises(ArrayConfigError, match=r'tuning\.tracker\.gate_sigmas: unknown setting'):
        MicLocalizer(config_with({'tracker': {'gate_sigmas': 3.0}}))
    with pytest.raises(ArrayConfigError, match=r'tuning\.detector\.camera_gamma: 9 is outside 0\.2 \.\. 5'):
        MicLocalizer(config_with({'detector': {'camera_gamma': 9}}))
    with pytest.raises(ArrayConfigError, match=r'marker_pose\.principal_point_std_px: must be a list'):
        MicLocalizer(config_with({'marker_pose': {'principal_point_std_px': 'wide'}}))


def test_intrinsics_uncertainty_can_be_changed_and_is_checked():
    loc = MicLocalizer(parse_array_config(ARRAY))
    loc.set_intrinsics_uncertainty(0.01, 1.5)
    assert loc.pose_settings.focal_rel_std == 0.01 and loc.pose_settings.principal_point_std_px == (1.5, 1.5)
    assert loc.pose_settings.corner_sigma_px == 0.3
    with pytest.raises(ValueError, match='focal_rel_std'):
        loc.set_intrinsics_uncertainty(math.nan, 0.5)


def test_constructors_take_settings_objects_only():
    with pytest.raises(TypeError, match='TrackerSettings'):
        MicrophoneTracker({'gate_sigma': 3.0})
    with pytest.raises(TypeError, match='DetectorSettings'):
        MicLocalizer(parse_array_config(ARRAY), detector=TrackerSettings())
