# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
audio_capture: a sounddevice (PortAudio) input stream published as ``audio`` packets.

The PortAudio callback only copies the block, its ADC time, the arrival time and the status flags into a
bounded queue (never blocking, never touching ROS). A publisher thread stamps the blocks with
:class:`~dynarray_ros.audio.capture_clock.CaptureClock` (sample counter anchored to PortAudio's ADC time
mapped to the node clock, or to the callback arrival time when the host reports no ADC time), converts them to
PointCloud2 (one FLOAT32 field per microphone of the array file, in file order) and publishes them on
``audio`` with reliable QoS. When the device disappears (no blocks for ``device_timeout``, stream error)
the node says so on ``/diagnostics`` and in its log, and re-opens it with exponential back-off; stamps
after a reconnection are anchored afresh.
"""

import math
import queue
import sys
import threading
import time

import numpy as np
from rcl_interfaces.msg import IntegerRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import PointCloud2

from dynarray_ros.audio.capture_clock import CaptureClock
from dynarray_ros.core.array_config import load_array_config
from dynarray_ros.core.diagnostics import Diagnostics, ERROR, OK, WARN
from dynarray_ros.ros.codecs.audio import audio_to_pointcloud2
from dynarray_ros.ros.codecs.diagnostics import diagnostic_array
from dynarray_ros.ros.node_runner import run_node

NS_PER_S = 1_000_000_000


class ParameterError(ValueError):
    """An invalid parameter value, refused at start-up with the reason."""


def _descriptor(text, read_only=True, **ranges):
    # numbers and the device accept any type on the command line (sample_rate:=11025 is an integer to
    # rcl, device:=3 too) and are checked by _number/_parse_device instead of rclpy's type check
    d = ParameterDescriptor(description=text, read_only=read_only,
                            dynamic_typing='float_range' in ranges or 'dynamic' in ranges)
    if 'int_range' in ranges:
        lo, hi = ranges['int_range']
        d.integer_range = [IntegerRange(from_value=lo, to_value=hi, step=1)]
    return d


def _number(name, value, lo, hi):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ParameterError(f'{name} must be a number, got {value!r}')
    if not lo <= value <= hi:
        raise ParameterError(f'{name}={value} is outside {lo:g}..{hi:g}')
    return float(value)


PARAMETERS = [
    # name, default, description, ranges
    ('array_file', '', 'array description YAML; empty = the installed config/array.yaml', {}),
    ('device', '', 'PortAudio input device: index, or a substring of its name (e.g. "pulse"); '
                   'empty = the default input device', {'dynamic': True}),
    ('channels', 0, 'channels to open; 0 = highest microphone channel of the array file + 1',
     {'int_range': (0, 256)}),
    ('sample_rate', 0.0, 'Hz; 0 = the array file sample_rate', {'float_range': (0.0, 384000.0)}),
    ('packet_samples', 0, 'samples per packet (PortAudio blocksize); 0 = the array file packet_samples',
     {'int_range': (0, 1 << 20)}),
    ('latency', 'high', 'PortAudio suggested input latency: "high", "low" or seconds', {}),
    ('queue_size', 64, 'blocks buffered between the audio callback and the publisher',
     {'int_range': (2, 100000)}),
    ('qos_depth', 50, 'depth of the reliable audio publisher', {'int_range': (10, 100000)}),
    ('clock_warmup_packets', 8, 'packets whose ADC times place the stamp anchor at start',
     {'int_range': (1, 1000)}),
    ('clock_tolerance', 0.25, 's of stamp-vs-ADC error tolerated before slewing (running median)',
     {'float_range': (0.0, 10.0)}),
    ('clock_history', 64, 'packets in the running median of the stamp-vs-ADC error',
     {'int_range': (1, 100000)}),
    ('clock_step', 1.0, 's of stamp-vs-ADC error beyond which the anchor is re-placed',
     {'float_range': (0.001, 100.0)}),
    ('clock_max_slew_ppm', 500.0, 'largest anchor correction per packet (ppm of its duration)',
     {'float_range': (0.0, 100000.0)}),
    ('device_timeout', 0.0, 's without blocks before the device counts as lost; 0 = max(1 s, 4 packets)',
     {'float_range': (0.0, 3600.0)}),
    ('device_start_timeout', 5.0, 's allowed for the first block after opening (PulseAudio start-up)',
     {'float_range': (0.0, 3600.0)}),
    ('retry_initial', 0.5, 's before the first re-open attempt', {'float_range': (0.01, 3600.0)}),
    ('retry_max', 10.0, 'longest wait between re-open attempts (s)', {'float_range': (0.01, 3600.0)}),
    ('diagnostics_period', 1.0, 's between /diagnostics messages', {'float_range': (0.05, 3600.0)}),
]


class AudioCapture(Node):
    """Publishes the capture device's channels as ``audio`` packets (see the module docstring)."""

    def __init__(self, **kwargs):
        super().__init__('audio_capture', **kwargs)
        for name, default, text, ranges in PARAMETERS:
            self.declare_parameter(name, default, _descriptor(text, **ranges))
        p = {name: self.get_parameter(name).value for name, *_ in PARAMETERS}
        for name, _, _, ranges in PARAMETERS:
            if 'float_range' in ranges:
                p[name] = _number(name, p[name], *ranges['float_range'])
        self.config = load_array_config(p['array_file'] or None)
        for w in self.config.warnings:
            self.get_logger().warning(f'array file {self.config.source}: {w}')
        cfg = self.config
        self.sample_rate = float(p['sample_rate'] or cfg.sample_rate)
        self.packet_samples = int(p['packet_samples'] or cfg.packet_samples)
        self.channels = int(p['channels'] or cfg.n_channels)
        if self.channels < cfg.n_channels:
            raise ParameterError(f'channels={self.channels} is less than the array file needs '
                                 f'(highest microphone channel + 1 = {cfg.n_channels})')
        self.device = _parse_device(p['device'])
        self.latency = _parse_latency(p['latency'])
        if p['clock_tolerance'] >= p['clock_step']:
            raise ParameterError(f'clock_tolerance ({p["clock_tolerance"]} s) must be below clock_step '
                                 f'({p["clock_step"]} s)')
        if p['retry_initial'] > p['retry_max']:
            raise ParameterError(f'retry_initial ({p["retry_initial"]} s) exceeds retry_max '
                                 f'({p["retry_max"]} s)')
        self.params = p
        self.packet_duration = self.packet_samples / self.sample_rate
        self.device_timeout = p['device_timeout'] or max(1.0, 4 * self.packet_duration)
        self.names = cfg.names
        self.channel_index = np.array([m.channel for m in cfg.microphones])

        qos = QoSProfile(depth=p['qos_depth'], reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST)
        self.audio_pub = self.create_publisher(PointCloud2, 'audio', qos)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.diag = Diagnostics(f'{self.get_fully_qualified_name()}: audio capture',
                                hardware_id=f'device={p["device"] or "default"}')
        self.diag_lock = threading.Lock()
        self._queue = queue.Queue(maxsize=p['queue_size'])
        self._stop = threading.Event()
        self._generation = 0
        self._cb_index = 0
        self._cb_queue_full = 0
        self._state = 'starting'
        self._delivered = False
        self.diag_timer = self.create_timer(p['diagnostics_period'], self._publish_diagnostics)
        self._thread = threading.Thread(target=self._run, name='audio_capture_publisher', daemon=True)
        self._thread.start()
        self.get_logger().info(
            f'audio_capture: {len(self.names)} microphones {self.names} from channels '
            f'{self.channel_index.tolist()} of {self.channels}, {self.sample_rate:g} Hz, '
            f'{self.packet_samples} samples/packet, device {p["device"] or "default"!r}, '
            f'array file {cfg.source}')

    # ------------------------------------------------------------------------------ audio thread side

    def _callback(self, indata, frames, time_info, status):
        # PortAudio thread: copy and enqueue only
        index = self._cb_index
        self._cb_index += frames
        item = (self._generation, indata.copy(), index, frames, time_info.inputBufferAdcTime,
                time_info.currentTime, time.monotonic_ns(), bool(status.input_overflow))
        try:
            self._queue.put_nowait(item)
        except queue.Full:
            self._cb_queue_full += 1

    # ------------------------------------------------------------------------------ publisher thread

    def _now_ns(self):
        return self.get_clock().now().nanoseconds

    def _set_state(self, state, level=None, message=None):
        with self.diag_lock:
            self._state = state
            self.diag.set_value('state', state)
            if message:
                self.diag.report(level, message, self._now_ns() / NS_PER_S)

    def _run(self):
        wait = self.params['retry_initial']
        while not self._stop.is_set() and self.context.ok():
            try:
                stream = self._open()
            except Exception as exc:  # noqa: B902 - PortAudio/sounddevice raise assorted types
                with self.diag_lock:
                    self.diag.count('device open failures')
                msg = f'cannot open input device {self.params["device"] or "default"!r}: {exc}'
                self._set_state('waiting for device', ERROR, msg)
                self.get_logger().error(f'{msg}; retrying in {wait:.2g} s')
                self._stop.wait(wait)
                wait = min(2 * wait, self.params['retry_max'])
                self._rescan_devices()  # a device plugged in meanwhile is only seen after re-initialisation
                continue
            self._delivered = False
            try:
                reason = self._pump(stream)
            except Exception as exc:  # noqa: B902 - keep capturing whatever went wrong; say what it was
                if self._stop.is_set() or not self.context.ok():
                    break
                reason = f'internal error: {exc!r}'
                self.get_logger().error(f'audio_capture publisher failed: {exc!r}')
            finally:
                self._close(stream)
            if self._stop.is_set() or not self.context.ok():
                break
            with self.diag_lock:
                self.diag.count('device lost')
            if self._delivered:
                wait = self.params['retry_initial']  # it worked: a new loss starts the back-off afresh
            self._set_state('device lost', ERROR, f'input device lost: {reason}')
            self.get_logger().error(f'input device lost ({reason}); re-opening in {wait:.2g} s')
            self._stop.wait(wait)
            # a device that came back but keeps failing gets the same growing back-off
            wait = min(2 * wait, self.params['retry_max'])
            if reason != 'stopped':
                self._rescan_devices()

    def _rescan_devices(self):
        # PortAudio enumerates devices only at initialisation: re-initialise to see a re-plugged device
        try:
            import sounddevice as sd
            sd._terminate()
            sd._initialize()
        except Exception as exc:  # noqa: B902
            self.get_logger().warning(f'PortAudio re-initialisation failed: {exc}')

    def _open(self):
        import sounddevice as sd  # imported here: a host without PortAudio gets a clear, retried error
        self._generation += 1
        self._cb_index = 0
        stream = sd.InputStream(samplerate=self.sample_rate, blocksize=self.packet_samples,
                                device=self.device, channels=self.channels, dtype='float32',
                                latency=self.latency, callback=self._callback)
        try:
            stream.start()
        except Exception:  # noqa: B902
            stream.close(ignore_errors=True)
            raise
        info = sd.query_devices(stream.device)
        with self.diag_lock:
            self.diag.set_value('device name', info['name'])
            self.diag.set_value('input latency (s)', float(stream.latency))
        self.get_logger().info(f'opened input device {info["name"]!r} ({stream.channels} channels, '
                               f'{stream.samplerate:g} Hz, latency {stream.latency:.3f} s)')
        return stream

    def _close(self, stream):
        try:
            stream.abort(ignore_errors=True)
            stream.close(ignore_errors=True)
        except Exception as exc:  # noqa: B902
            self.get_logger().warning(f'closing the input stream failed: {exc}')

    def _measure_offsets(self, stream):
        """(node clock - PortAudio stream clock, node clock - monotonic) in ns, least-delay of 3 tries."""
        best = None
        for _ in range(3):
            m0 = time.monotonic_ns()
            s = stream.time
            r = self._now_ns()
            m1 = time.monotonic_ns()
            if best is None or m1 - m0 < best[0]:
                best = (m1 - m0, r - int(round(s * NS_PER_S)), r - (m0 + m1) // 2)
        return best[1], best[2]

    def _pump(self, stream):
        p = self.params
        clock = CaptureClock(self.sample_rate, warmup=p['clock_warmup_packets'],
                             tolerance_s=p['clock_tolerance'], step_s=p['clock_step'],
                             max_slew_ppm=p['clock_max_slew_ppm'], history=p['clock_history'])
        adc_offset, mono_offset = self._measure_offsets(stream)
        last_measure = time.monotonic()
        last_block = time.monotonic()
        expected_index = 0
        got_block = False
        latency_ns = int(stream.latency * NS_PER_S)
        generation = self._generation
        self._set_state('running')
        with self.diag_lock:
            self.diag.clear()
        while not self._stop.is_set() and self.context.ok():
            try:
                item = self._queue.get(timeout=0.1)
            except queue.Empty:
                if not stream.active:
                    return self._flush(clock, 'stream stopped by PortAudio')
                timeout = self.device_timeout if got_block else max(self.device_timeout,
                                                                    p['device_start_timeout'])
                if time.monotonic() - last_block > timeout:
                    return self._flush(clock, f'no audio for {timeout:.2g} s')
                continue
            gen, block, index, frames, adc, current, arrival_mono, overflow = item
            if gen != generation:
                continue  # left over from a previous stream
            last_block = time.monotonic()
            got_block = self._delivered = True
            if last_block - last_measure > 1.0:
                a, m = self._measure_offsets(stream)
                # follow slow changes, jump on clock steps (NTP, suspend)
                adc_offset = _follow(adc_offset, a)
                mono_offset = _follow(mono_offset, m)
                last_measure = last_block
            block_ns = clock.offset_ns(frames)
            if adc and adc > 0 and current and current > 0:
                source = 'portaudio_adc'
                observed = int(round(adc * NS_PER_S)) + adc_offset
                latest = int(round(current * NS_PER_S)) + adc_offset - block_ns
            else:
                source = 'callback_arrival'
                latest = arrival_mono + mono_offset - block_ns
                observed = latest - latency_ns
            dropped = (index - expected_index) // max(1, self.packet_samples)
            expected_index = index + frames
            n_steps = len(clock.steps)
            ready = clock.push(block, index, frames, observed, discontinuity=overflow, latest_ns=latest)
            with self.diag_lock:
                self.diag.set_value('clock', source if clock.anchored else source + ' (warming up)')
                self.diag.set_value('clock convention', clock.convention)
                self.diag.set_value('clock causality violations', clock.causality_violations)
                if overflow:
                    self.diag.count('input overflows')
                    self.diag.report(WARN, 'input overflow (samples lost by the device)', last_block)
                if dropped > 0:
                    self.diag.count('dropped packets', dropped)
                    self.diag.report(WARN, 'audio queue full: packets dropped', last_block)
                for step in clock.steps[n_steps:]:
                    self.diag.count('clock steps')
                    lost = round(step.jump_ns / (self.packet_duration * NS_PER_S))
                    if lost > 0:
                        self.diag.count('dropped packets', lost)
                    self.get_logger().warning(f'stamp clock re-anchored by {step.jump_ns / 1e9:+.4f} s '
                                              f'({step.reason})')
                self.diag.set_value('clock error (s)', clock.last_error_ns / NS_PER_S)
                self.diag.set_value('clock slew total (s)', clock.slew_total_ns / NS_PER_S)
                self.diag.set_value('queue depth', self._queue.qsize())
                self.diag.set_value('queue full events', self._cb_queue_full)
            for data, stamp_ns in ready:
                self._publish(data, stamp_ns)
        return self._flush(clock, 'stopped')

    def _flush(self, clock, reason):
        # blocks still held for the clock warm-up are published (with the anchor they give), not dropped
        if self.context.ok():
            for data, stamp_ns in clock.flush():
                self._publish(data, stamp_ns)
        return reason

    def _publish(self, block, stamp_ns):
        frames = block[:, self.channel_index].T
        msg = audio_to_pointcloud2(frames, self.names, stamp_ns, self.config.base_frame)
        try:
            self.audio_pub.publish(msg)
        except Exception:  # noqa: B902
            if not self.context.ok():
                return  # shutting down (SIGINT/SIGTERM): the context went away under us
            raise
        now = self._now_ns()
        with self.diag_lock:
            self.diag.count('packets published')
            self.diag.tick('packets', now / NS_PER_S)
            # end of the packet's last sample to publication
            self.diag.latency('capture', (now - stamp_ns) / NS_PER_S - frames.shape[1] / self.sample_rate)

    # ------------------------------------------------------------------------------ executor side

    def _publish_diagnostics(self):
        now = self._now_ns()
        with self.diag_lock:
            status = self.diag.status(now / NS_PER_S)
            rate = self.diag.rate('packets', now / NS_PER_S)
        if self._state == 'running' and status.level == OK:
            status.message = f'capturing {rate:.2f} packets/s'
        self.diag_pub.publish(diagnostic_array([status], now))

    def destroy_node(self):
        """Stop the publisher thread and close the stream, then destroy the node."""
        self._stop.set()
        self._thread.join(timeout=5.0)
        return super().destroy_node()


def _follow(old, new, jump_ns=50_000_000):
    # low-pass a clock offset, but take a step (NTP correction, suspend) at once
    return new if abs(new - old) > jump_ns else old + (new - old) // 10


def _parse_device(text):
    text = str(text).strip()
    if not text:
        return None
    if text.lstrip('-').isdigit():
        index = int(text)
        if index < 0:
            raise ParameterError(f'device index must be >= 0, got {index}')
        return index
    return text


def _parse_latency(text):
    text = str(text).strip().lower()
    if text in ('high', 'low'):
        return text
    try:
        value = float(text)
    except ValueError:
        raise ParameterError(f'latency must be "high", "low" or seconds, got {text!r}') from None
    if not (math.isfinite(value) and value > 0):
        raise ParameterError(f'latency must be a positive number of seconds, got {text!r}')
    return value


def main(args=None):
    """Run the node (``ros2 run dynarray_ros audio_capture``)."""
    return run_node('audio_capture', AudioCapture, args, refusals=(ParameterError,))


if __name__ == '__main__':
    sys.exit(main())
