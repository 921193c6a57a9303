# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
audio_capture: parameters refused with reasons, and the real audio path through PulseAudio.

The PulseAudio test is the whole chain a robot uses: an 8-channel, 11025 Hz null sink (scripts/pulse.sh)
fed by ``pacat`` with a distinct tone per channel, read by the installed ``audio_capture`` executable
through sounddevice/PortAudio's ALSA ``pulse`` device with ``PULSE_SOURCE=dynarray8.monitor``, and
received here over DDS (loopback, private domain).
"""

import subprocess
import threading
import time

import numpy as np
import pytest
import yaml

from conftest import ROOT

FS = 11025
N = 2048
CHANNEL_MAP = 'front-left,front-right,rear-left,rear-right,front-center,lfe,side-left,side-right'
# one tone per channel, resolvable at 5.4 Hz bins and not harmonics of each other
FREQS = [310.0, 470.0, 630.0, 790.0, 950.0, 1110.0, 1270.0, 1430.0]
NAMES = ['mic_fl', 'mic_fr', 'mic_rl', 'mic_rr', 'mic_fc', 'mic_lfe', 'mic_sl', 'mic_sr']
BLOCK_NS = N * 10 ** 9 / FS
SLEW_NS = BLOCK_NS * 500e-6 + 1  # audio_capture's default clock_max_slew_ppm


def _array_file(tmp_path):
    doc = yaml.safe_load((ROOT / 'config' / 'array.yaml').read_text())
    mics = []
    # listed out of channel order: names, not positions, must carry the channels
    for ch in (3, 0, 7, 1, 5, 2, 6, 4):
        if ch < 2:
            mics.append({'name': NAMES[ch], 'channel': ch, 'mount': 'robot',
                         'position': [0.0, 0.1 * ch, 1.2]})
        else:
            mics.append({'name': NAMES[ch], 'channel': ch, 'mount': 'fiducial', 'fiducial_id': 10 + ch,
                         'offset': [0.0, -0.1, 0.0]})
    doc['microphones'] = mics
    path = tmp_path / 'array8.yaml'
    path.write_text(yaml.safe_dump(doc))
    return path, [m['name'] for m in mics]


@pytest.mark.ros
@pytest.mark.parametrize('params,reason', [
    ({'channels': 2}, 'channels=2 is less than the array file needs'),
    ({'array_file': '/nonexistent/array.yaml'}, 'cannot read the array file'),
    ({'latency': 'fast'}, 'latency must be'),
    ({'clock_tolerance': 1.0, 'clock_step': 0.5}, 'clock_tolerance (1.0 s) must be below clock_step'),
    ({'sample_rate': 'abc'}, 'sample_rate: must be a number'),
])
def test_invalid_parameters_are_refused_at_start(ros_process, params, reason):
    node = ros_process('audio_capture', params=params)
    assert node.wait(timeout=20) == 2
    assert reason in node.log()


def _tones(seconds):
    t = np.arange(int(seconds * FS)) / FS
    return np.stack([0.2 * np.sin(2 * np.pi * f * t) for f in FREQS], axis=1).astype('<f4')


def _collect(ros_node):
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import PointCloud2

    from dynarray_ros.ros.codecs.audio import names_of, pointcloud2_to_audio
    from dynarray_ros.ros.codecs.diagnostics import diagnostic_values
    from dynarray_ros.ros.codecs.stamps import time_to_ns

    node, spin_until = ros_node('audio_capture_test')
    packets, diags = [], []

    def on_audio(msg):
        packets.append((time_to_ns(msg.header.stamp), msg.header.frame_id, names_of(msg),
                        pointcloud2_to_audio(msg), node.get_clock().now().nanoseconds))

    def on_diag(msg):
        for s in msg.status:
            if 'audio capture' in s.name:
                level = s.level[0] if isinstance(s.level, (bytes, bytearray)) else int(s.level)
                diags.append((level, s.message, diagnostic_values(s)))

    node.create_subscription(PointCloud2, 'audio', on_audio,
                             QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE))
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)
    return packets, diags, spin_until


def _loud(packet):
    return np.sqrt(np.mean(packet[3].frames.astype(float) ** 2, axis=1)).min() > 0.1


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.pulseaudio
def test_pulseaudio_null_sink_to_named_channels(pulse_server, ros_process, ros_node, tmp_path):
    # pulse_server first: it is torn down last, after the node has stopped
    array_file, file_names = _array_file(tmp_path)
    capture = ros_process('audio_capture', env=pulse_server,
                          params={'array_file': str(array_file), 'device': 'pulse', 'channels': 8})
    packets, diags, spin_until = _collect(ros_node)
    assert spin_until(lambda: len(packets) >= 2 or not capture.running(), 30), 'no audio packets arrived'
    assert capture.running()

    signal = _tones(5.0)
    player = subprocess.Popen(['pacat', '--playback', '--device=dynarray8', '--channels=8', f'--rate={FS}',
                               '--format=float32le', f'--channel-map={CHANNEL_MAP}', '--raw',
                               '--latency-msec=500'], stdin=subprocess.PIPE, env={**pulse_server},
                              stderr=subprocess.PIPE)
    feeder = threading.Thread(target=lambda: player.communicate(signal.tobytes(), timeout=30))
    feeder.start()
    t_end = time.monotonic() + 20
    # the tone is over once loud packets were seen and then quiet ones follow
    assert spin_until(lambda: any(map(_loud, packets)) and not _loud(packets[-1]) and
                      len(packets) - max(i for i, p in enumerate(packets) if _loud(p)) > 2,
                      t_end - time.monotonic()), f'{len(packets)} packets, {sum(map(_loud, packets))} loud'
    feeder.join(timeout=10)
    spin_until(lambda: diags and int(diags[-1][2].get('packets published', 0)) >= len(packets), 3)

    stamps = np.array([p[0] for p in packets], dtype=np.int64)
    # layout: every packet is 2048 samples of the 8 named channels in array-file order, base frame
    for stamp, frame_id, names, decoded, _ in packets:
        assert frame_id == 'base_link' and names == file_names
        assert decoded.frames.shape == (8, N)
    # stamps: monotonic and gap-free, one packet duration apart: exactly (integer-ns rounding) unless the
    # clock slews towards the ADC times, then by at most clock_max_slew_ppm (500 ppm = 93 us, about one
    # sample period) - the PulseAudio plug-in's ADC times wander most on a loaded machine
    spacing = np.diff(stamps)
    assert np.all(np.abs(spacing - BLOCK_NS) <= SLEW_NS), f'spacing (ns) {sorted(set(spacing.tolist()))}'
    n_exact = int(np.sum(np.abs(spacing - BLOCK_NS) <= 1.0))
    # stamps are acquisition times: a packet cannot arrive before its last sample was captured (up to the
    # +-0.15 s the PulseAudio plug-in's ADC times wander, see capture_clock), and delivery is bounded
    # (the first 8 packets wait for the clock warm-up; on a loaded CI machine the null sink's monitor
    # buffers up to about half a second, seen as a steady 0.51 s, so the bound is 1 s, not a latency claim)
    delay = (np.array([p[4] for p in packets]) - stamps - BLOCK_NS) / 1e9
    assert delay.min() > -0.15 and np.median(delay) < 1.0, f'delays {np.round(delay, 3)}'

    level, message, values = diags[-1]
    assert values['clock'] == 'portaudio_adc', values
    assert int(values.get('dropped packets', 0)) == 0 and int(values.get('input overflows', 0)) == 0
    assert int(values['packets published']) >= len(packets)

    loud = [i for i, p in enumerate(packets) if _loud(p)]
    assert len(loud) >= 20, f'only {len(loud)} packets carry the tones (5 s = 27 packets)'
    inner = loud[1:-1]  # wholly inside the tone
    by_name = {n: k for k, n in enumerate(file_names)}
    bins = np.fft.rfftfreq(N, 1 / FS)
    for i in inner:
        spec = np.abs(np.fft.rfft(packets[i][3].frames * np.hanning(N), axis=1))
        for ch, name in enumerate(NAMES):
            assert abs(bins[spec[by_name[name]].argmax()] - FREQS[ch]) <= FS / N, \
                (i, name, bins[spec.argmax(axis=1)], np.sqrt(np.mean(packets[i][3].frames ** 2, axis=1)))
    # gap-free samples: across the inner packets each channel is ONE continuous sinusoid at its frequency
    t = np.arange(len(inner) * N) / FS
    assert inner == list(range(inner[0], inner[-1] + 1))
    for ch, name in enumerate(NAMES):
        x = np.concatenate([packets[i][3].frames[by_name[name]] for i in inner]).astype(float)
        basis = np.stack([np.sin(2 * np.pi * FREQS[ch] * t), np.cos(2 * np.pi * FREQS[ch] * t)], axis=1)
        coef, *_ = np.linalg.lstsq(basis, x, rcond=None)
        residual = np.sqrt(np.mean((x - basis @ coef) ** 2))
        assert np.hypot(*coef) == pytest.approx(0.2, rel=0.01) and residual < 1e-3, (name, residual)

    print(f'{len(packets)} packets ({n_exact} of {len(spacing)} spacings exact, slew '
          f'{values["clock slew total (s)"]} s), clock {values["clock"]} ({values["clock convention"]}), '
          f'delivery delay median {np.median(delay) * 1e3:.1f} ms, max {delay.max() * 1e3:.1f} ms')


def _pactl(env, *args):
    return subprocess.run(['pactl', *args], env=env, capture_output=True, text=True, timeout=10,
                          check=True).stdout


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.pulseaudio
def test_device_loss_is_reported_and_capture_resumes(pulse_server, ros_process, ros_node):
    capture = ros_process('audio_capture', env=pulse_server,
                          params={'device': 'pulse', 'channels': 8, 'retry_initial': 0.3, 'retry_max': 1.0})
    packets, diags, spin_until = _collect(ros_node)
    assert spin_until(lambda: len(packets) >= 3, 30), 'no audio packets arrived'
    # the sink (and with it the monitor the node reads) disappears
    modules = _pactl(pulse_server, 'list', 'short', 'modules').splitlines()
    line = next(x for x in modules if 'module-null-sink' in x)
    module_id, _, sink_args = line.split('\t')[:3]
    _pactl(pulse_server, 'unload-module', module_id)
    lost_at = len(packets)

    def lost():
        return [m for level, m, v in diags if int(v.get('device lost', 0)) >= 1 and level == 2]

    assert spin_until(lambda: lost(), 15), f'no device-lost diagnostics: {diags[-1:]}'
    message = lost()[0]
    assert 'input device lost' in message or 'cannot open input device' in message
    outage_packets = len(packets) - lost_at
    time.sleep(1.5)
    _pactl(pulse_server, 'load-module', 'module-null-sink', *sink_args.split())
    resumed_at = len(packets)
    assert spin_until(lambda: len(packets) >= resumed_at + 3, 30), 'capture did not resume'
    assert capture.running()
    stamps = np.array([p[0] for p in packets], dtype=np.int64)
    gaps = np.diff(stamps)
    assert np.all(gaps > 0), 'stamps went backwards across the reconnection'
    # one gap (the outage) at least 1.5 s long; every other spacing one packet (within the slew bound)
    big = np.flatnonzero(np.abs(gaps - BLOCK_NS) > SLEW_NS)
    assert len(big) == 1 and gaps[big[0]] > 1.5e9, (big, gaps[big])
    print(f'outage: {outage_packets} packets delivered after unloading, gap {gaps[big[0]] / 1e9:.2f} s, '
          f'diagnostics: {diags[-1][1]}')
