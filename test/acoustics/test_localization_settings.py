# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""The audio path's settings dataclasses: defaults, ranges, relations, and what the stages take from them."""

from dataclasses import FrozenInstanceError

import numpy as np
import pytest

from dynarray_ros.acoustics.evidence_grid import EvidenceSettings
from dynarray_ros.acoustics.source_extraction import ExtractionSettings
from dynarray_ros.acoustics.source_localization import SETTINGS_CLASSES, SourceLocalizer
from dynarray_ros.acoustics.source_refinement import RefinementSettings
from dynarray_ros.acoustics.spatial_likelihood import LikelihoodSettings, SpatialLikelihood
from dynarray_ros.core.array_config import TUNING_SECTIONS
from dynarray_ros.core.spatial_grid import GridSpec
from dynarray_ros.core.tunables import settings_from_mapping, TunableError, tunables_of

GRID = GridSpec(np.array([0.0, 0.0, 0.0]), np.array([2.0, 2.0, 1.0]), 0.1)
FS = 11025.0


@pytest.mark.parametrize('cls', list(SETTINGS_CLASSES.values()))
def test_every_field_is_documented_and_the_defaults_pass_their_own_ranges(cls):
    assert cls.SECTION in TUNING_SECTIONS and SETTINGS_CLASSES[cls.SECTION] is cls
    for name, default, meta in tunables_of(cls):
        assert meta.doc, name
        if isinstance(default, (int, float)) and not isinstance(default, bool):
            assert meta.lo is not None and meta.hi is not None, name
            assert meta.lo <= default <= meta.hi, name
    assert settings_from_mapping(cls, {}, cls.SECTION) == cls()
    with pytest.raises(FrozenInstanceError):
        setattr(cls(), tunables_of(cls)[0][0], tunables_of(cls)[0][1])


@pytest.mark.parametrize('make, message', [
    (lambda: LikelihoodSettings(n_delays=1), r'^n_delays: 1 is outside 2 \.\. 65535'),
    (lambda: LikelihoodSettings(band_low_hz=3000.0, band_high_hz=300.0), 'band_high_hz 300 must be above'),
    (lambda: LikelihoodSettings(window='kaiser'), '^window: must be one of'),
    (lambda: EvidenceSettings(p_min=0.5), r'^p_min: 0\.5 is outside 1e-06 \.\. 0\.499999$'),
    (lambda: EvidenceSettings(p_max=0.5), r'^p_max: 0\.5 is outside 0\.500001 \.\. 0\.999999$'),
    (lambda: LikelihoodSettings(table_oversampling=0), r'^table_oversampling: 0 is outside 0\.1 \.\. 1000'),
    (lambda: EvidenceSettings(forgetting=1.0), r'^forgetting: 1 is outside 0 \.\. 0\.999'),
    (lambda: ExtractionSettings(cluster_fraction=0.0), '^cluster_fraction: 0 is outside'),
    (lambda: RefinementSettings(search_radius=0.01, search_step=0.05), 'exceeds the search cube'),
    (lambda: RefinementSettings(subdivisions=2.5), '^subdivisions: must be an integer'),
])
def test_bad_settings_are_refused_naming_the_field(make, message):
    with pytest.raises(ValueError, match=message):
        make()


def test_a_bad_value_from_a_mapping_names_its_section():
    with pytest.raises(TunableError, match=r'^refinement\.image_weight: -1 is outside'):
        settings_from_mapping(RefinementSettings, {'image_weight': -1.0}, 'refinement')


def test_band_edges_map_to_the_gcc_phat_band():
    assert LikelihoodSettings().band(FS) is None
    assert LikelihoodSettings(band_low_hz=200.0).band(FS) == (200.0, FS / 2)
    assert LikelihoodSettings(band_low_hz=200.0, band_high_hz=4000.0).band(FS) == (200.0, 4000.0)
    sl = SpatialLikelihood(GRID, FS, 343.0, LikelihoodSettings(band_high_hz=2000.0))
    assert sl.band == (0.0, 2000.0) and sl.tau_resolution == pytest.approx(1.0 / 4000.0)


def test_the_localizer_builds_its_stages_from_the_settings():
    loc = SourceLocalizer(GRID, FS, 340.0, likelihood=LikelihoodSettings(min_separation=0.01),
                          evidence=EvidenceSettings(p_min=0.1, p_max=0.8, forgetting=0.2, scaling='minmax'),
                          extraction=ExtractionSettings(every_packet=False),
                          refinement=RefinementSettings(floor_height=0.5, max_geometries=5,
                                                        image_separation=0.1))
    assert loc.min_separation == 0.01 and loc.likelihood.settings.min_separation == 0.01
    ev = loc.evidence
    assert (ev.p_min, ev.p_max, ev.forgetting, ev.scaling) == (0.1, 0.8, 0.2, 'minmax')
    assert loc.floor.floor_height == 0.5 and loc.floor.max_geometries == 5
    assert loc.floor.image_separation == 0.1 and loc.floor.speed_of_sound == 340.0
    assert SourceLocalizer(GRID, FS, refinement=RefinementSettings(floor_reflection=False)).floor is None
    with pytest.raises(TypeError, match='evidence must be EvidenceSettings'):
        SourceLocalizer(GRID, FS, evidence={'forgetting': 0.1})
