# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""The array file's per-microphone ``latency`` key: default, bounds, and what the localizer receives."""

import copy
import warnings

import pytest
import yaml

from dynarray_ros.core.array_config import (ArrayConfigError, default_array_file, MAX_LATENCY_S,
                                            parse_array_config)

DOC = yaml.safe_load(default_array_file().read_text(encoding='utf-8'))


def _with(index, value):
    doc = copy.deepcopy(DOC)
    doc['microphones'][index]['latency'] = value
    return doc


def test_default_is_zero_and_only_set_latencies_are_listed():
    config = parse_array_config(copy.deepcopy(DOC))
    assert all(m.latency == 0.0 for m in config.microphones)
    assert config.latencies == {}
    with warnings.catch_warnings():
        warnings.simplefilter('error')          # a known key: no unknown-key warning
        config = parse_array_config(_with(2, 0.0031))
    assert config.microphone('wireless_a').latency == 0.0031
    assert config.latencies == {'wireless_a': 0.0031}
    # integers are seconds too, and a robot microphone may have one
    assert parse_array_config(_with(0, 0)).latencies == {}
    assert parse_array_config(_with(0, MAX_LATENCY_S)).microphone('robot_left').latency == MAX_LATENCY_S


@pytest.mark.parametrize('value, message', [(-0.001, r'\[0, 0.1\] s'), (3.0, 'not milliseconds'),
                                            ('3ms', 'must be a number'), (float('nan'), 'finite'),
                                            (True, 'must be a number')])
def test_bad_latencies_are_refused_with_the_key(value, message):
    with pytest.raises(ArrayConfigError, match=r'microphones\[3\]\.latency: .*' + message):
        parse_array_config(_with(3, value))
