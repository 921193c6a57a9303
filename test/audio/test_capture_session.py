# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""The capture loop against a scripted device: open failures, back-off, stamping, channels, loss, stop."""

import logging
import threading
import time
from types import SimpleNamespace

import numpy as np

from dynarray_ros.audio.capture_clock import CaptureClock
from dynarray_ros.audio.capture_session import CaptureSession
from dynarray_ros.audio.capture_settings import CaptureFormat, CaptureSettings
from dynarray_ros.core.diagnostics import Diagnostics, ERROR, OK

NS = 1_000_000_000
FS = 8000.0
N = 80  # 10 ms packets


class FakeStream:
    def __init__(self):
        self.active = True
        self.latency = 0.02
        self.channels = 3
        self.samplerate = FS
        self.device = 0
        self.time = 200.0  # PortAudio's stream clock, s


class ScriptedDevice:
    """Fails ``failures`` opens, then delivers ``blocks`` blocks once and stops; later opens fail."""

    def __init__(self, failures, blocks):
        self.failures = failures
        self.blocks = blocks
        self.opens = 0
        self.closed = 0
        self.rescans = 0

    def open(self, callback):
        self.opens += 1
        if self.opens <= self.failures or self.opens > self.failures + 1:
            raise OSError('no such device')
        stream = FakeStream()
        for k in range(self.blocks):
            data = np.tile(np.arange(3, dtype=np.float32), (N, 1)) + k  # channel c holds c + k
            adc = 100.0 + k * N / FS
            callback(data, N, SimpleNamespace(inputBufferAdcTime=adc, currentTime=adc + N / FS),
                     SimpleNamespace(input_overflow=False))
        stream.active = False  # the device went away after its blocks
        return stream

    def device_name(self, stream):
        return 'scripted'

    def close(self, stream):
        self.closed += 1

    def rescan(self):
        self.rescans += 1


def _session(device, published):
    settings = CaptureSettings(retry_initial=0.01, retry_max=0.04, clock_warmup_packets=4)
    fmt = CaptureFormat(FS, N, 3, ('b', 'a'), np.array([2, 0]), device_timeout_s=1.0)

    def publish(frames, stamp_ns):
        published.append((frames.copy(), stamp_ns))
        return True

    return CaptureSession(settings, fmt, device, Diagnostics('test capture'), lambda: 1200 * NS, publish,
                          logging.getLogger('test_capture_session'))


def _wait(condition, timeout=10.0):
    end = time.monotonic() + timeout
    while not condition() and time.monotonic() < end:
        time.sleep(0.01)
    return condition()


def test_open_failures_back_off_then_blocks_are_stamped_and_the_loss_reported():
    device, published = ScriptedDevice(failures=2, blocks=10), []
    session = _session(device, published)
    thread = threading.Thread(target=session.run, daemon=True)
    thread.start()
    try:
        assert _wait(lambda: len(published) == 10 and device.opens >= 4)
    finally:
        session.stop()
        thread.join(5.0)
    assert not thread.is_alive()
    # every block, including the four held for the warm-up, with exactly spaced stamps
    stamps = np.array([s for _, s in published])
    clock = CaptureClock(FS)
    assert np.all(np.diff(stamps) == clock.offset_ns(N))
    assert abs(stamps[0] - 1100 * NS) < 1000  # ADC time 100 s + (node 1200 s - stream 200 s)
    # microphone b is device channel 2, a is channel 0
    frames, _ = published[3]
    assert frames.shape == (2, N) and np.all(frames[0] == 5.0) and np.all(frames[1] == 3.0)
    d = session.diag
    assert d.get('device open failures') >= 2 and d.get('device lost') >= 1
    assert d.get('packets published') == 10
    assert device.closed >= 1 and device.rescans >= 3
    status = session.status(1200.0)
    assert status.level == ERROR and dict(status.values)['clock'] == 'portaudio_adc'


def test_status_while_capturing_gives_the_packet_rate():
    session = _session(ScriptedDevice(0, 0), [])
    session.state = 'running'
    for k in range(20):
        session.diag.tick('packets', k * 0.1)
    status = session.status(2.0)
    assert status.level == OK and status.message.startswith('capturing') and 'packets/s' in status.message


def test_stop_ends_the_loop_while_waiting_to_retry():
    device = ScriptedDevice(failures=10 ** 6, blocks=0)
    session = _session(device, [])
    thread = threading.Thread(target=session.run, daemon=True)
    thread.start()
    assert _wait(lambda: device.opens >= 2)
    session.stop()
    thread.join(2.0)
    assert not thread.is_alive() and session.state == 'waiting for device'
