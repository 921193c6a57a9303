# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
A capture session: open the input device, stamp its blocks, hand them on; re-open it when it is lost.

:meth:`CaptureSession.run` is the body of a capture thread. It opens the device
(:class:`~dynarray_ros.audio.portaudio_input.PortAudioInput`), takes the blocks the PortAudio callback
queued (:class:`~dynarray_ros.audio.block_queue.BlockQueue`), stamps them with a
:class:`~dynarray_ros.audio.capture_clock.CaptureClock` fed by
:class:`~dynarray_ros.audio.stream_timing.StreamTiming`, and gives each packet of the array's microphones
with its stamp to the caller's ``publish``. When the stream stops, no block arrives for the device timeout
or anything fails, the device counts as lost: the session says so in its diagnostics and log and re-opens
it after a :class:`~dynarray_ros.audio.reconnect_backoff.ReconnectBackoff` wait; stamps after a
reconnection are anchored afresh. Blocks still held for the clock warm-up are handed on, not dropped.
"""

import threading
import time
from typing import Callable

import numpy as np

from dynarray_ros.audio.block_queue import BlockQueue
from dynarray_ros.audio.capture_clock import CaptureClock
from dynarray_ros.audio.capture_settings import CaptureFormat, CaptureSettings
from dynarray_ros.audio.reconnect_backoff import ReconnectBackoff
from dynarray_ros.audio.stream_timing import StreamTiming
from dynarray_ros.core.diagnostics import Diagnostics, ERROR, OK, StatusReport, WARN

NS_PER_S = 1_000_000_000
# s the capture thread waits for a block before it looks at the stop flag, the stream and the timeout
QUEUE_POLL_S = 0.1
STOPPED = 'stopped'


class CaptureSession:
    """
    The capture loop of one input device (see the module docstring).

    Parameters
    ----------
    settings : CaptureSettings
        Queue, clock and reconnection settings.
    fmt : CaptureFormat
        Stream format and microphone channels.
    device : PortAudioInput
        Opens, closes and re-discovers the device.
    diagnostics : Diagnostics
        Receives counters, values and reports; read it through :meth:`status`.
    now_ns : callable () -> int
        The clock stamps are on (the node clock), ns.
    publish : callable (frames (n_mics, samples) float32, stamp_ns int) -> bool
        Hands on one packet; returns False when it was not sent because the process is shutting down.
    log : logger
        ``info``, ``warning`` and ``error`` methods taking a message.
    ok : callable () -> bool
        False once the process shuts down (the loop then ends).

    """

    def __init__(self, settings: CaptureSettings, fmt: CaptureFormat, device, diagnostics: Diagnostics,
                 now_ns: Callable[[], int], publish: Callable[[np.ndarray, int], bool], log,
                 ok: Callable[[], bool] = lambda: True, device_label: str = 'default'):
        self.settings = settings
        self.format = fmt
        self.device = device
        self.diag = diagnostics
        self.lock = threading.Lock()
        self.queue = BlockQueue(settings.queue_size)
        self.backoff = ReconnectBackoff(settings.retry_initial, settings.retry_max)
        self.device_label = device_label
        self.state = 'starting'
        self._now_ns = now_ns
        self._publish = publish
        self._log = log
        self._ok = ok
        self._stop = threading.Event()
        self._delivered = False

    def running(self) -> bool:
        """Whether the loop should go on (not stopped, process not shutting down)."""
        return not self._stop.is_set() and self._ok()

    def stop(self) -> None:
        """Ask :meth:`run` to end (within `QUEUE_POLL_S` or the current back-off wait)."""
        self._stop.set()

    def run(self) -> None:
        """Capture until :meth:`stop` or shutdown, re-opening the device whenever it is lost."""
        while self.running():
            try:
                stream = self._open()
            except Exception as exc:  # noqa: B902 - PortAudio/sounddevice raise assorted types
                self._open_failed(exc)
                continue
            reason = self._capture(stream)
            if not self.running():
                break
            self._lost(reason)

    def status(self, now_s: float) -> StatusReport:
        """Diagnostics status at ``now_s`` (node clock, s); while capturing fine, the packet rate."""
        with self.lock:
            status = self.diag.status(now_s)
            rate = self.diag.rate('packets', now_s)
        if self.state == 'running' and status.level == OK:
            status.message = f'capturing {rate:.2f} packets/s'
        return status

    # ------------------------------------------------------------------------------ device life cycle

    def _set_state(self, state, level=None, message=None):
        with self.lock:
            self.state = state
            self.diag.set_value('state', state)
            if message:
                self.diag.report(level, message, self._now_ns() / NS_PER_S)

    def _open(self):
        self.queue.start_stream()
        stream = self.device.open(self.queue.callback)
        name = self.device.device_name(stream)
        with self.lock:
            self.diag.set_value('device name', name)
            self.diag.set_value('input latency (s)', float(stream.latency))
        self._log.info(f'opened input device {name!r} ({stream.channels} channels, '
                       f'{stream.samplerate:g} Hz, latency {stream.latency:.3f} s)')
        return stream

    def _open_failed(self, exc):
        wait = self.backoff.next_wait()
        with self.lock:
            self.diag.count('device open failures')
        msg = f'cannot open input device {self.device_label!r}: {exc}'
        self._set_state('waiting for device', ERROR, msg)
        self._log.error(f'{msg}; retrying in {wait:.2g} s')
        self._stop.wait(wait)
        self._rescan()  # a device plugged in meanwhile is only seen after re-initialisation

    def _capture(self, stream):
        self._delivered = False
        try:
            return self._pump(stream)
        except Exception as exc:  # noqa: B902 - keep capturing whatever went wrong; say what it was
            if not self.running():
                return STOPPED
            self._log.error(f'audio_capture publisher failed: {exc!r}')
            return f'internal error: {exc!r}'
        finally:
            self._close(stream)

    def _lost(self, reason):
        with self.lock:
            self.diag.count('device lost')
        if self._delivered:
            self.backoff.reset()  # it worked: a new loss starts the back-off afresh
        wait = self.backoff.next_wait()  # a device that keeps failing gets a growing back-off
        self._set_state('device lost', ERROR, f'input device lost: {reason}')
        self._log.error(f'input device lost ({reason}); re-opening in {wait:.2g} s')
        self._stop.wait(wait)
        if reason != STOPPED:
            self._rescan()

    def _close(self, stream):
        try:
            self.device.close(stream)
        except Exception as exc:  # noqa: B902
            self._log.warning(f'closing the input stream failed: {exc}')

    def _rescan(self):
        try:
            self.device.rescan()
        except Exception as exc:  # noqa: B902
            self._log.warning(f'PortAudio re-initialisation failed: {exc}')

    # ------------------------------------------------------------------------------ blocks to packets

    def _pump(self, stream):
        s, fmt = self.settings, self.format
        clock = CaptureClock(fmt.sample_rate, warmup=s.clock_warmup_packets, tolerance_s=s.clock_tolerance,
                             step_s=s.clock_step, max_slew_ppm=s.clock_max_slew_ppm, history=s.clock_history)
        timing = StreamTiming(lambda: stream.time, self._now_ns, stream.latency)
        last_block = time.monotonic()
        expected_index = 0
        got_block = False
        generation = self.queue.generation
        self._set_state('running')
        with self.lock:
            self.diag.clear()
        while self.running():
            block = self.queue.get(QUEUE_POLL_S)
            if block is None:
                if not stream.active:
                    return self._flush(clock, 'stream stopped by PortAudio')
                timeout = fmt.device_timeout_s if got_block else max(fmt.device_timeout_s,
                                                                     s.device_start_timeout)
                if time.monotonic() - last_block > timeout:
                    return self._flush(clock, f'no audio for {timeout:.2g} s')
                continue
            if block.generation != generation:
                continue  # left over from a previous stream
            last_block = time.monotonic()
            got_block = self._delivered = True
            timing.refresh(last_block)
            when = timing.block_time(block, clock.offset_ns(block.frames))
            dropped = (block.index - expected_index) // max(1, fmt.packet_samples)
            expected_index = block.index + block.frames
            n_steps = len(clock.steps)
            ready = clock.push(block.samples, block.index, block.frames, when.observed_ns,
                               discontinuity=block.overflow, latest_ns=when.latest_ns)
            self._account(clock, when.source, block.overflow, dropped, clock.steps[n_steps:], last_block)
            for data, stamp_ns in ready:
                self._emit(data, stamp_ns)
        return self._flush(clock, STOPPED)

    def _account(self, clock, source, overflow, dropped, new_steps, now_s):
        packet_ns = self.format.packet_duration_s * NS_PER_S
        with self.lock:
            d = self.diag
            d.set_value('clock', source if clock.anchored else source + ' (warming up)')
            d.set_value('clock convention', clock.convention)
            d.set_value('clock causality violations', clock.causality_violations)
            if overflow:
                d.count('input overflows')
                d.report(WARN, 'input overflow (samples lost by the device)', now_s)
            if dropped > 0:
                d.count('dropped packets', dropped)
                d.report(WARN, 'audio queue full: packets dropped', now_s)
            for step in new_steps:
                d.count('clock steps')
                lost = round(step.jump_ns / packet_ns)
                if lost > 0:
                    d.count('dropped packets', lost)
                self._log.warning(f'stamp clock re-anchored by {step.jump_ns / 1e9:+.4f} s ({step.reason})')
            d.set_value('clock error (s)', clock.last_error_ns / NS_PER_S)
            d.set_value('clock slew total (s)', clock.slew_total_ns / NS_PER_S)
            d.set_value('queue depth', self.queue.depth())
            d.set_value('queue full events', self.queue.full_events)

    def _flush(self, clock, reason):
        if self._ok():
            for data, stamp_ns in clock.flush():
                self._emit(data, stamp_ns)
        return reason

    def _emit(self, block, stamp_ns):
        frames = block[:, self.format.channel_index].T
        if not self._publish(frames, stamp_ns):
            return
        now = self._now_ns()
        with self.lock:
            self.diag.count('packets published')
            self.diag.tick('packets', now / NS_PER_S)
            # end of the packet's last sample to publication
            duration_s = frames.shape[1] / self.format.sample_rate
            self.diag.latency('capture', (now - stamp_ns) / NS_PER_S - duration_s)
