# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""AirSettings: the speed of sound from the array file, or from the air temperature (``tuning.air``)."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from dynarray_ros.acoustics.air import AirSettings
from dynarray_ros.acoustics.source_localization import SourceLocalizer
from dynarray_ros.core.spatial_grid import GridSpec
from dynarray_ros.core.tunables import settings_from_mapping, TunableError

GRID = GridSpec(np.array([0.0, 0.0, 0.0]), np.array([1.0, 1.0, 0.5]), 0.1)


def test_the_array_file_speed_is_kept_unless_the_temperature_is_used():
    assert AirSettings().speed_of_sound(340.0) == 340.0
    assert AirSettings(temperature=35.0).speed_of_sound(340.0) == 340.0
    at_20 = AirSettings(use_temperature=True).speed_of_sound(340.0)
    assert at_20 == pytest.approx(343.2, abs=0.05)
    warm = AirSettings(use_temperature=True, temperature=29.0).speed_of_sound(340.0)
    assert warm == pytest.approx(331.3 * math.sqrt(1 + 29.0 / 273.15))
    # about 0.6 m/s per degC: +9 degC is the +1.5 % of the robustness table
    assert warm / at_20 - 1 == pytest.approx(0.0150, abs=0.001)


def test_a_temperature_outside_the_range_is_refused_naming_the_key():
    with pytest.raises(TunableError, match=r'^air\.temperature: 80 is outside -40 \.\. 60 degC'):
        settings_from_mapping(AirSettings, {'use_temperature': True, 'temperature': 80.0}, 'air')
    with pytest.raises(TunableError, match='^use_temperature: must be true or false'):
        AirSettings(use_temperature=1)


def test_the_localizer_computes_every_delay_with_the_air_speed():
    cfg = SimpleNamespace(sample_rate=11025.0, speed_of_sound=343.0, grid=GRID)
    plain = SourceLocalizer.from_config(cfg)
    assert plain.speed_of_sound == plain.likelihood.speed_of_sound == plain.floor.speed_of_sound == 343.0
    cold = SourceLocalizer.from_config(cfg, tuning={'air': {'use_temperature': True, 'temperature': 0.0}})
    assert cold.speed_of_sound == pytest.approx(331.3)
    assert cold.likelihood.speed_of_sound == cold.floor.speed_of_sound == cold.speed_of_sound
    built = SourceLocalizer(GRID, 11025.0, 343.0, air=AirSettings(use_temperature=True, temperature=0.0))
    assert built.speed_of_sound == cold.speed_of_sound
    with pytest.raises(TypeError, match='air must be AirSettings'):
        SourceLocalizer(GRID, 11025.0, air={'temperature': 0.0})
