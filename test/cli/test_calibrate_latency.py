# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""``calibrate_latency``: a simulated WAV / .npy recording in, the array file's latency lines out."""

import re
import subprocess

import numpy as np
import pytest
import scipy.io.wavfile
import yaml

from dynarray_ros.cli.calibrate_latency import main
from dynarray_ros.core.array_config import load_array_config
from dynarray_ros.simulation.acoustic_simulator import AcousticScene
from dynarray_ros.simulation.channel_latency import delay_rows

CONFIG = load_array_config()
SOURCE = np.array([0.25, 0.0, 1.0])                    # base frame, m: a loudspeaker on the robot
WIRELESS = {'wireless_a': [1.5, 1.0, 0.8], 'wireless_b': [-1.0, 2.0, 0.5]}
LATENCIES = {'wireless_a': 0.00337, 'wireless_b': 0.001831}   # 37.15 and 20.19 samples at 11025 Hz


def _recording():
    """(n_samples, n_channels) float32, column = device channel, 3 s of white noise with LATENCIES."""
    fs = CONFIG.sample_rate
    pos = {m.name: m.position for m in CONFIG.microphones if m.mount == 'robot'}
    pos.update({k: np.array(v) for k, v in WIRELESS.items()})
    order = sorted(CONFIG.microphones, key=lambda m: m.channel)
    scene = AcousticScene(None, SOURCE, fs, np.random.default_rng(0).standard_normal(int(fs * 10)),
                          sensor_noise_db=-30, speed_of_sound=CONFIG.speed_of_sound, seed=0)
    x = scene.render(np.array([pos[m.name] for m in order]), 0.0, int(fs * 3))
    x = delay_rows(x, [LATENCIES.get(m.name, 0.0) for m in order], fs)
    return (0.5 * x / np.abs(x).max()).T.astype(np.float32)


def _pasted(text):
    return {m.group(1): float(m.group(2)) for m in re.finditer(r'^(\w+): \{latency: ([0-9.]+)\}', text, re.M)}


def test_wav_with_a_positions_file(tmp_path, capsys):
    wav = tmp_path / 'rec.wav'
    scipy.io.wavfile.write(wav, int(CONFIG.sample_rate), _recording())
    positions = tmp_path / 'wireless.yaml'
    positions.write_text(yaml.safe_dump(WIRELESS))
    assert main([str(wav), '--source', *map(str, SOURCE), '--positions', str(positions)]) == 0
    out = capsys.readouterr().out
    assert 'reference: robot_left' in out
    got = _pasted(out)
    assert set(got) == {'robot_right', 'wireless_a', 'wireless_b'}
    for name, value in got.items():
        assert value == pytest.approx(LATENCIES.get(name, 0.0), abs=0.05e-3)


def test_npy_with_mic_arguments_and_a_missing_position(tmp_path, capsys):
    npy = tmp_path / 'rec.npy'
    np.save(npy, _recording())
    argv = [str(npy), '--source', *map(str, SOURCE), '--mic', 'wireless_a', *map(str, WIRELESS['wireless_a'])]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert 'left out (no position): wireless_b' in out
    assert _pasted(out)['wireless_a'] == pytest.approx(LATENCIES['wireless_a'], abs=0.05e-3)


def test_errors_are_reported_with_exit_code_2(tmp_path, capsys):
    wav = tmp_path / 'rec.wav'
    scipy.io.wavfile.write(wav, 16000, _recording())
    assert main([str(wav), '--source', '0', '0', '1']) == 2
    assert 'recorded at 16000 Hz' in capsys.readouterr().err
    assert main([str(tmp_path / 'none.wav'), '--source', '0', '0', '1']) == 2
    assert 'cannot read the recording' in capsys.readouterr().err
    assert main([str(wav), '--source', '0', '0', '1', '--mic', 'nobody', '0', '0', '0']) == 2
    assert 'not a microphone' in capsys.readouterr().err
    mono = tmp_path / 'mono.npy'
    np.save(mono, np.zeros(4096))
    assert main([str(mono), '--source', '0', '0', '1']) == 2
    assert 'channels' in capsys.readouterr().err


def test_installed_executable_runs(installed, tmp_path):
    npy = tmp_path / 'rec.npy'
    np.save(npy, _recording())
    argv = [str(installed('calibrate_latency')), str(npy), '--source', *map(str, SOURCE),
            '--mic', 'wireless_a', *map(str, WIRELESS['wireless_a'])]
    done = subprocess.run(argv, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert _pasted(done.stdout)['wireless_a'] == pytest.approx(LATENCIES['wireless_a'], abs=0.05e-3)
