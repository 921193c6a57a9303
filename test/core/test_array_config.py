# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""The array description file: the shipped file loads, every malformed key is refused by name."""

import copy
from pathlib import Path
import warnings

import numpy as np
import pytest
import yaml

from dynarray_ros.core.array_config import (ArrayConfigError, ArrayConfigWarning, default_array_file,
                                            load_array_config, parse_array_config)

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def doc():
    return yaml.safe_load((ROOT / 'config' / 'array.yaml').read_text())


def test_shipped_file_matches_the_contract():
    cfg = load_array_config(ROOT / 'config' / 'array.yaml')
    assert cfg.sample_rate == 11025 and cfg.packet_samples == 2048 and cfg.speed_of_sound == 343.0
    assert (cfg.world_frame, cfg.base_frame) == ('odom', 'base_link')
    assert cfg.names == ['robot_left', 'robot_right', 'wireless_a', 'wireless_b']
    assert cfg.n_channels == 4
    assert cfg.microphone('wireless_a').fiducial_id == 7
    np.testing.assert_allclose(cfg.microphone('wireless_b').offset, [0.0, -0.1, 0.0])
    assert cfg.microphone('robot_left').mount == 'robot'
    assert cfg.grid.shape == (60, 60, 30)
    assert cfg.marker_size(cfg.microphone('wireless_a')) == pytest.approx(0.12)
    assert set(cfg.by_fiducial_id()) == {7, 8}
    # the camera looks along base +x: the optical z axis maps to base x, optical x (right) to base -y,
    # optical y (down) to base -z
    T = cfg.camera.transform
    np.testing.assert_allclose(T.rotation @ [0, 0, 1], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(T.rotation @ [1, 0, 0], [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(T.rotation @ [0, 1, 0], [0, 0, -1], atol=1e-12)
    assert cfg.packet_duration == pytest.approx(2048 / 11025)


def test_default_file_exists_and_loads():
    path = default_array_file()
    assert path.is_file()
    assert load_array_config().source == str(path)


def _set(d, path, value):
    keys = path.split('.')
    for k in keys[:-1]:
        d = d[int(k)] if isinstance(d, list) else d[k]
    last = keys[-1]
    if value is KeyError:
        del d[last]
    elif isinstance(d, list):
        d[int(last)] = value
    else:
        d[last] = value


BAD = [
    ('sample_rate', KeyError, 'sample_rate: missing'),
    ('sample_rate', -5, 'sample_rate: must be positive'),
    ('sample_rate', '11025', 'sample_rate: must be a number'),
    ('sample_rate', float('nan'), 'sample_rate: must be finite'),
    ('packet_samples', 2048.5, 'packet_samples: must be an integer'),
    ('packet_samples', 0, 'packet_samples: must be >= 1'),
    ('packet_samples', True, 'packet_samples: must be an integer'),
    ('speed_of_sound', 3430, 'speed_of_sound: 3430 m/s is outside'),
    ('frames', 'odom', 'frames: must be a mapping'),
    ('frames.base', 'odom', 'frames.base: must differ'),
    ('frames.world', '', 'frames.world: must be a non-empty string'),
    ('camera.position', [0, 1], 'camera.position: must be a list of 3 numbers'),
    ('camera.orientation', [0, 0, 0, 2], 'camera.orientation: '),
    ('camera.orientation', [0, 0, 'x', 1], 'camera.orientation[2]: must be a number'),
    ('fiducials.dictionary', 'DICT_4X4_51', "fiducials.dictionary: 'DICT_4X4_51' is not an OpenCV"),
    ('fiducials.size', 0, 'fiducials.size: must be positive'),
    ('microphones', [], 'microphones: must be a non-empty list'),
    ('microphones.2.fiducial_id', KeyError, "microphones[2].fiducial_id: missing for mount 'fiducial'"),
    ('microphones.2.fiducial_id', -1, 'microphones[2].fiducial_id: must be >= 0'),
    ('microphones.0.position', KeyError, "microphones[0].position: missing for mount 'robot'"),
    ('microphones.0.mount', 'wall', 'microphones[0].mount: must be one of robot, fiducial'),
    ('microphones.1.name', 'robot_left', "microphones[1].name: 'robot_left' is already used by "
                                         "microphones[0]"),
    ('microphones.3.channel', 2, 'microphones[3].channel: 2 is already used by microphones[2]'),
    ('microphones.3.fiducial_id', 7, 'microphones[3].fiducial_id: 7 is already used by microphones[2]'),
    ('microphones.1.channel', -1, 'microphones[1].channel: must be >= 0'),
    ('microphones.1.name', 'robot right', 'microphones[1].name: must not contain white space'),
    ('microphones.0.fiducial_id', 3, "microphones[0].fiducial_id: only for mount 'fiducial'"),
    ('microphones.2.position', [0, 0, 0], "microphones[2].position: only for mount 'robot'"),
    ('microphones.2.size', -0.1, 'microphones[2].size: must be positive'),
    ('microphones.2', 'wireless_a', 'microphones[2]: must be a mapping'),
    ('grid.resolution', 0, 'grid.resolution: must be positive'),
    ('grid.max', [3.0, 3.0, 3.05], 'grid: '),
    ('grid.min', [-3.0, -3.0], 'grid.min: must be a list of 3 numbers'),
]


@pytest.mark.parametrize('path,value,message', BAD, ids=[f'{p}={v!r}' for p, v, _ in BAD])
def test_malformed_key_is_refused_by_name(doc, path, value, message):
    bad = copy.deepcopy(doc)
    _set(bad, path, value)
    with pytest.raises(ArrayConfigError) as err:
        parse_array_config(bad)
    assert str(err.value).startswith(message), str(err.value)


def test_not_a_mapping_and_file_errors(tmp_path):
    with pytest.raises(ArrayConfigError, match='must be a mapping'):
        parse_array_config(['a'])
    with pytest.raises(ArrayConfigError, match='cannot read'):
        load_array_config(tmp_path / 'absent.yaml')
    broken = tmp_path / 'broken.yaml'
    broken.write_text('sample_rate: [1, 2\n')
    with pytest.raises(ArrayConfigError, match='not valid YAML') as err:
        load_array_config(broken)
    assert str(broken) in str(err.value)


def test_nearly_unit_quaternion_is_normalised(doc):
    doc['camera']['orientation'] = [-0.501, 0.5, -0.5, 0.5]
    q = parse_array_config(doc).camera.orientation
    assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-12)


def test_unknown_keys_are_warned_not_refused(doc):
    doc['temperature_c'] = 21.0
    doc['microphones'][0]['gain_db'] = 3
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always')
        cfg = parse_array_config(doc)
    texts = [str(w.message) for w in caught if issubclass(w.category, ArrayConfigWarning)]
    assert any('temperature_c: unknown key' in t for t in texts)
    assert any('microphones[0].gain_db: unknown key' in t for t in texts)
    assert len(cfg.warnings) == 2


def test_channels_may_skip_indices_and_offset_defaults_to_zero(doc):
    doc['microphones'][3]['channel'] = 7
    del doc['microphones'][2]['offset']
    cfg = parse_array_config(doc)
    assert cfg.n_channels == 8
    np.testing.assert_array_equal(cfg.microphone('wireless_a').offset, np.zeros(3))
    assert cfg.by_channel()[7].name == 'wireless_b'


def test_ego_noise_is_a_list_of_base_frame_positions_and_optional(doc):
    doc['ego_noise'] = [[-0.2, 0.0, 0.4], [0.1, 0.05, 0.2]]
    with warnings.catch_warnings():
        warnings.simplefilter('error')          # a known key: no unknown-key warning
        cfg = parse_array_config(doc)
    np.testing.assert_array_equal(np.array(cfg.ego_noise), [[-0.2, 0.0, 0.4], [0.1, 0.05, 0.2]])
    del doc['ego_noise']
    assert parse_array_config(doc).ego_noise == []


@pytest.mark.parametrize('value, message', [([-0.2, 0.0, 0.4], r'ego_noise\[0\]: must be a list of 3'),
                                            ('fan', 'ego_noise: must be a list of base-frame positions'),
                                            ([[0.0, 0.0]], r'ego_noise\[0\]: must be a list of 3'),
                                            ([[0.0, 'x', 0.0]], r'ego_noise\[0\]\[1\]')])
def test_bad_ego_noise_is_refused_with_the_key(doc, value, message):
    doc['ego_noise'] = value
    with pytest.raises(ArrayConfigError, match=message):
        parse_array_config(doc)
