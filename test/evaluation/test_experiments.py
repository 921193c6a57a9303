# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""The trials localize with the array file's tuning, as the node does."""

from pathlib import Path

from dynarray_ros.acoustics.air import AirSettings
from dynarray_ros.acoustics.source_extraction import ExtractionSettings
from dynarray_ros.acoustics.source_refinement import RefinementSettings
from dynarray_ros.core.array_config import load_array_config
from dynarray_ros.evaluation.experiments import localizer_settings

ARRAY = Path(__file__).resolve().parents[2] / 'config' / 'array.yaml'


def test_without_tuning_the_trials_use_the_defaults_extracting_once():
    settings = localizer_settings(load_array_config(str(ARRAY)))
    assert settings['refinement'] == RefinementSettings()
    assert settings['extraction'] == ExtractionSettings(every_packet=False)
    assert settings['air'] == AirSettings()
    assert set(settings) == {'likelihood', 'evidence', 'extraction', 'refinement', 'air', 'explaining_away',
                             'ego_noise'}
    # the file's fan and robot microphones, as the node's localizer has them
    assert settings['ego_noise'].robot_microphones == {'robot_left': (0.0, 0.15, 1.2),
                                                       'robot_right': (0.0, -0.15, 1.2)}
    assert settings['ego_noise'].sources.tolist() == [[-0.2, 0.0, 0.4]]


def test_the_array_files_tuning_reaches_the_trials_localizers(tmp_path):
    text = (ARRAY.read_text()
            + '\ntuning:\n  refinement: {image_weight: 0.75}\n  extraction: {cluster_fraction: 0.8}\n')
    path = tmp_path / 'carpet.yaml'
    path.write_text(text)
    settings = localizer_settings(load_array_config(str(path)))
    assert settings['refinement'].image_weight == 0.75
    assert settings['extraction'].cluster_fraction == 0.8
    assert settings['extraction'].every_packet is False
