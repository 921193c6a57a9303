# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Capture settings: device and latency parsing, relations between fields, the format from the array file."""

import pytest

from dynarray_ros.audio.capture_settings import (capture_format, CaptureSettingError, CaptureSettings,
                                                 parse_device, parse_latency)
from dynarray_ros.core.array_config import load_array_config
from dynarray_ros.core.tunables import settings_with, TunableError


def test_device_and_latency_parsing():
    assert parse_device('') is None and parse_device('3') == 3 and parse_device(3) == 3
    assert parse_device(' pulse ') == 'pulse'
    with pytest.raises(CaptureSettingError, match='>= 0'):
        parse_device('-1')
    assert parse_latency('HIGH') == 'high' and parse_latency('0.05') == 0.05
    for bad in ('fast', '-1', 'nan'):
        with pytest.raises(CaptureSettingError, match='latency'):
            parse_latency(bad)


def test_settings_are_checked_with_the_key_and_their_relations():
    with pytest.raises(TunableError, match='sample_rate: must be a number'):
        settings_with(CaptureSettings(), {'sample_rate': 'abc'})
    with pytest.raises(TunableError, match=r'clock_tolerance \(1.0 s\) must be below clock_step'):
        settings_with(CaptureSettings(), {'clock_tolerance': 1.0, 'clock_step': 0.5})
    with pytest.raises(TunableError, match='retry_initial'):
        settings_with(CaptureSettings(), {'retry_initial': 20.0})
    assert settings_with(CaptureSettings(), {'sample_rate': 11025}).sample_rate == 11025.0
    # built in code: the same declarations, the value converted to the field's type
    with pytest.raises(TunableError, match=r'^queue_size: 1 is outside 2 \.\. 100000$'):
        CaptureSettings(queue_size=1)
    assert type(CaptureSettings(sample_rate=8000).sample_rate) is float


def test_format_comes_from_the_array_file_unless_set():
    cfg = load_array_config(None)
    fmt = capture_format(CaptureSettings(), cfg)
    assert fmt.sample_rate == cfg.sample_rate and fmt.packet_samples == cfg.packet_samples
    assert fmt.channels == cfg.n_channels and list(fmt.names) == cfg.names
    assert fmt.channel_index.tolist() == [m.channel for m in cfg.microphones]
    # the default timeout: at least a second, at least four packets
    assert fmt.device_timeout_s == max(1.0, 4 * fmt.packet_duration_s)
    fmt = capture_format(CaptureSettings(sample_rate=8000.0, packet_samples=8000, device_timeout=2.5), cfg)
    assert fmt.packet_duration_s == 1.0 and fmt.device_timeout_s == 2.5
    with pytest.raises(CaptureSettingError, match='is less than the array file needs'):
        capture_format(CaptureSettings(channels=1), cfg)
