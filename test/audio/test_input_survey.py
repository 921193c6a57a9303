# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""input_survey.run_check: which arguments start the node, and refusals before any device is opened."""

from dynarray_ros.audio.input_survey import format_devices, run_check


def test_without_check_options_the_node_starts():
    assert run_check([]) is None
    assert run_check(['--ros-args', '-p', 'device:=pulse']) is None


def test_bad_levels_arguments_are_refused(capsys, tmp_path):
    assert run_check(['--levels', '--array-file', str(tmp_path / 'missing.yaml')]) == 2
    assert 'audio_capture:' in capsys.readouterr().err
    assert run_check(['--levels', '--seconds', '0']) == 2
    assert '--seconds must be > 0' in capsys.readouterr().err


def test_device_table():
    table = format_devices([{'index': 3, 'name': 'pulse', 'hostapi': 'ALSA', 'max_input_channels': 32,
                             'default_samplerate': 44100.0}]).splitlines()
    assert table[1].split() == ['3', 'pulse', 'ALSA', '32', '44100']
