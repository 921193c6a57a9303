# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
audio_capture's ROS-free bring-up checks through the PulseAudio virtual A/D (as test_audio_capture.py).

``--list-devices`` must list the ALSA ``pulse`` device; ``--levels`` must measure known per-channel levels
fed with ``pacat`` into the 8-channel null sink, and flag the silent and the clipped channel.
"""

import subprocess
import time

import numpy as np
import pytest
import yaml

from conftest import installed_exe, ROOT

FS = 11025
CHANNEL_MAP = 'front-left,front-right,rear-left,rear-right,front-center,lfe,side-left,side-right'
# per channel: sine amplitude, 0 = silent; channel 3 carries a full-scale square instead
AMPLITUDES = [0.5, 0.1, 0.0, None, 0.2, 0.05, 0.3, 0.02]
FREQS = [310.0, 470.0, 630.0, 790.0, 950.0, 1110.0, 1270.0, 1430.0]


def _signal(seconds):
    t = np.arange(int(seconds * FS)) / FS
    chans = []
    for amp, f in zip(AMPLITUDES, FREQS):
        chans.append(np.where(np.sin(2 * np.pi * 50 * t) >= 0, 1.0, -1.0) if amp is None
                     else amp * np.sin(2 * np.pi * f * t))
    return np.stack(chans, axis=1).astype('<f4')


def _array_file(tmp_path):
    doc = yaml.safe_load((ROOT / 'config' / 'array.yaml').read_text())
    doc['sample_rate'] = FS
    doc['microphones'] = [{'name': f'mic{ch}', 'channel': ch, 'mount': 'robot',
                           'position': [0.0, 0.1 * ch, 1.2]} for ch in (5, 0, 1, 2, 3, 4, 6, 7)]
    path = tmp_path / 'array8.yaml'
    path.write_text(yaml.safe_dump(doc))
    return path


def _run(env, *args):
    return subprocess.run([str(installed_exe('audio_capture')), *args], env=env, capture_output=True,
                          text=True, timeout=60)


@pytest.mark.ros
@pytest.mark.pulseaudio
def test_list_devices_shows_the_pulse_device(pulse_server, ros_env):
    proc = _run({**ros_env, **pulse_server}, '--list-devices')
    assert proc.returncode == 0, proc.stderr
    rows = [line.split() for line in proc.stdout.splitlines()[1:]]
    pulse = [r for r in rows if r[1] == 'pulse']
    assert pulse, proc.stdout
    assert int(pulse[0][-2]) >= 8 and float(pulse[0][-1]) > 0, proc.stdout
    assert 'rclpy' not in proc.stderr


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.pulseaudio
def test_levels_measure_each_channel(pulse_server, ros_env, tmp_path):
    env = {**ros_env, **pulse_server}
    player = subprocess.Popen(['pacat', '--playback', '--device=dynarray8', '--channels=8', f'--rate={FS}',
                               '--format=float32le', f'--channel-map={CHANNEL_MAP}', '--raw',
                               '--latency-msec=200'], stdin=subprocess.PIPE, env=env, stderr=subprocess.PIPE)
    try:
        player.stdin.write(_signal(1.5).tobytes())
        player.stdin.flush()
        time.sleep(1.0)
        proc = subprocess.Popen([str(installed_exe('audio_capture')), '--levels', '--seconds', '2',
                                 '--device', 'pulse', '--array-file', str(_array_file(tmp_path))],
                                env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        player.stdin.write(_signal(8.0).tobytes())
        player.stdin.close()
        out, err = proc.communicate(timeout=60)
    finally:
        player.kill()
        player.wait()
    assert proc.returncode == 0, err
    lines = out.splitlines()
    assert lines[0].split()[0] == 'name' and len(lines) == 9, out
    rows = {r[0]: r for r in (line.split() for line in lines[1:])}
    assert [line.split()[0] for line in lines[1:]] == [f'mic{ch}' for ch in (5, 0, 1, 2, 3, 4, 6, 7)]
    for ch, amp in enumerate(AMPLITUDES):
        name, channel, rms, peak, clipped, flag = rows[f'mic{ch}']
        assert int(channel) == ch
        if amp is None:
            assert flag == 'CLIPPED' and int(clipped) > 0 and float(rms) == pytest.approx(0.0, abs=0.2), out
        elif amp == 0:
            assert flag == 'DEAD', out
        else:
            assert flag == 'ok' and int(clipped) == 0, out
            assert float(rms) == pytest.approx(20 * np.log10(amp / np.sqrt(2)), abs=0.3), out
            assert float(peak) == pytest.approx(20 * np.log10(amp), abs=0.3), out
