# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Settings dataclasses: declared ranges are enforced, unknown keys and bad values are named."""

from dataclasses import dataclass
from typing import ClassVar, Tuple

import numpy as np
import pytest

from dynarray_ros.core.array_config import ArrayConfigError, load_array_config, parse_array_config
from dynarray_ros.core.tunables import (check_settings, OPEN_MARGIN, settings_from_mapping,
                                        settings_to_mapping, settings_with, tunable, TunableError,
                                        tunables_of)


@dataclass(frozen=True)
class _Example:
    SECTION: ClassVar[str] = 'likelihood'
    band_hz: Tuple[float, float] = tunable((300.0, 3000.0), 'frequency band', 'Hz', lo=0, hi=1e5)
    n_delays: int = tunable(2000, 'delay table size', lo=16, hi=100000)
    fraction: float = tunable(0.9, 'fraction', lo=0, hi=1, start_only=False)
    window: str = tunable('hann', 'window', choices=('hann', 'boxcar'))
    enabled: bool = tunable(True, 'on or off')

    def __post_init__(self):
        if self.band_hz[0] >= self.band_hz[1]:
            raise ValueError(f'band_hz: low edge {self.band_hz[0]:g} must be below {self.band_hz[1]:g}')


def test_defaults_and_overrides():
    s = settings_from_mapping(_Example, {'n_delays': 512, 'band_hz': [100, 4000], 'window': 'boxcar'}, 'x')
    assert s == _Example(band_hz=(100.0, 4000.0), n_delays=512, window='boxcar')
    assert settings_to_mapping(s)['band_hz'] == [100.0, 4000.0]
    assert settings_with(s, {'fraction': 0.5}).fraction == 0.5
    names = [name for name, _, _ in tunables_of(_Example)]
    assert names == ['band_hz', 'n_delays', 'fraction', 'window', 'enabled']
    assert 'range 0 .. 1' in tunables_of(_Example)[2][2].describe()


@pytest.mark.parametrize('values, message', [
    ({'n_delay': 5}, 'x.n_delay: unknown setting'),
    ({'n_delays': 8}, 'x.n_delays: 8 is outside 16 .. 100000'),
    ({'n_delays': 2.5}, 'x.n_delays: must be an integer'),
    ({'fraction': float('nan')}, 'x.fraction: must be finite'),
    ({'fraction': '0.5'}, 'x.fraction: must be a number'),
    ({'enabled': 1}, 'x.enabled: must be true or false'),
    ({'window': 'hamming'}, 'x.window: must be one of hann, boxcar'),
    ({'band_hz': [100]}, 'x.band_hz: must be a list of 2 numbers'),
    ({'band_hz': [3000, 100]}, 'x: band_hz: low edge 3000 must be below 100'),
])
def test_bad_values_are_named(values, message):
    with pytest.raises(TunableError, match='^' + message.replace('.', r'\.').replace('(', r'\(')):
        settings_from_mapping(_Example, values, 'x')


@dataclass(frozen=True)
class _Checked:
    """A settings dataclass built in code: its declarations are checked, then one relation."""

    band_hz: Tuple[float, float] = tunable((300.0, 3000.0), 'frequency band', 'Hz', lo=0, hi=1e5)
    n_delays: int = tunable(2000, 'delay table size', lo=16, hi=100000)
    gain: float = tunable(1.0, 'gain', lo=OPEN_MARGIN, hi=10)
    window: str = tunable('hann', 'window', choices=('hann', 'boxcar'))
    enabled: bool = tunable(True, 'on or off')

    def __post_init__(self):
        check_settings(self)
        if not self.band_hz[0] < self.band_hz[1]:
            raise ValueError(f'band_hz: low edge {self.band_hz[0]:g} must be below {self.band_hz[1]:g}')


def test_check_settings_stores_the_declared_types():
    s = _Checked(band_hz=[100, np.float32(4000.0)], n_delays=np.int64(512), gain=2)
    assert s.band_hz == (100.0, 4000.0) and all(type(v) is float for v in s.band_hz)
    assert type(s.n_delays) is int and s.n_delays == 512
    assert type(s.gain) is float and s.gain == 2.0
    assert type(_Checked(n_delays=64.0).n_delays) is int
    assert _Checked() == _Checked(band_hz=(300, 3000), n_delays=2000, gain=1)
    assert settings_with(_Checked(), {'gain': 3}).gain == 3.0


@pytest.mark.parametrize('values, message', [
    ({'n_delays': 8}, 'n_delays: 8 is outside 16 .. 100000'),
    ({'n_delays': 512.5}, 'n_delays: must be an integer, got 512.5'),
    ({'n_delays': True}, 'n_delays: must be an integer'),
    ({'gain': 0.0}, 'gain: 0 is outside 1e-06 .. 10'),
    ({'gain': float('inf')}, 'gain: must be finite'),
    ({'gain': '2'}, 'gain: must be a number'),
    ({'band_hz': (100.0, -1.0)}, 'band_hz[1]: -1 is outside 0 .. 100000 Hz'),
    ({'band_hz': 300.0}, 'band_hz: must be a list of 2 numbers'),
    ({'window': 'kaiser'}, 'window: must be one of hann, boxcar'),
    ({'enabled': np.bool_(True)}, 'enabled: must be true or false'),
])
def test_check_settings_refuses_a_value_its_declaration_refuses(values, message):
    escaped = message.replace('.', r'\.').replace('[', r'\[').replace(']', r'\]')
    with pytest.raises(TunableError, match='^' + escaped):
        _Checked(**values)


def test_check_settings_runs_before_the_relations_and_needs_an_instance():
    with pytest.raises(ValueError, match='^band_hz: low edge 3000 must be below 100'):
        _Checked(band_hz=[3000, 100])
    with pytest.raises(TunableError, match=r'^x: band_hz: low edge 3000 must be below 100'):
        settings_with(_Checked(), {'band_hz': [3000, 100]}, 'x')
    with pytest.raises(TypeError, match='needs a settings instance'):
        check_settings(_Checked)


def _doc(tuning):
    doc = {'sample_rate': 11025, 'packet_samples': 2048, 'speed_of_sound': 343.0,
           'frames': {'world': 'odom', 'base': 'base_link'},
           'camera': {'frame': 'cam', 'position': [0, 0, 1], 'orientation': [0, 0, 0, 1]},
           'fiducials': {'dictionary': 'DICT_4X4_50', 'size': 0.1},
           'microphones': [{'name': 'a', 'channel': 0, 'mount': 'robot', 'position': [0, 0, 1]},
                           {'name': 'b', 'channel': 1, 'mount': 'robot', 'position': [0.3, 0, 1]}],
           'grid': {'min': [-1, -1, 0], 'max': [1, 1, 1], 'resolution': 0.1}}
    if tuning is not None:
        doc['tuning'] = tuning
    return doc


def test_array_file_tuning_section():
    cfg = parse_array_config(_doc({'likelihood': {'n_delays': 1000}}))
    assert cfg.settings(_Example).n_delays == 1000
    assert parse_array_config(_doc(None)).settings(_Example) == _Example()
    with pytest.raises(ArrayConfigError, match=r'tuning\.likelihood\.n_delays: 3 is outside'):
        parse_array_config(_doc({'likelihood': {'n_delays': 3}})).settings(_Example)
    with pytest.raises(ArrayConfigError, match=r'tuning\.likelyhood: unknown section'):
        parse_array_config(_doc({'likelyhood': {}}))
    with pytest.raises(ArrayConfigError, match=r'tuning\.likelihood: must be a mapping'):
        parse_array_config(_doc({'likelihood': [1, 2]}))


def test_shipped_array_file_has_valid_tuning():
    cfg = load_array_config()
    assert isinstance(cfg.tuning, dict)
