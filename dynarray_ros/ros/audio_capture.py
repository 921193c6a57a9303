# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
audio_capture: a sounddevice (PortAudio) input stream published as ``audio`` packets.

The capture is a :class:`~dynarray_ros.audio.capture_session.CaptureSession` on the node's worker
thread: the PortAudio callback only queues blocks (never blocking, never touching ROS); the session stamps
them with :class:`~dynarray_ros.audio.capture_clock.CaptureClock` (sample counter anchored to PortAudio's
ADC time mapped to the node clock, or to the callback arrival time when the host reports no ADC time) and,
when the device disappears (no blocks for ``device_timeout``, stream error), says so and re-opens it with
exponential back-off; stamps after a reconnection are anchored afresh. This node reads the parameters,
converts each packet to PointCloud2 (one FLOAT32 field per microphone of the array file, in file order),
publishes it on ``audio`` with reliable QoS and the session's health on ``/diagnostics``.
"""

from dataclasses import dataclass
import sys

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from sensor_msgs.msg import PointCloud2

from dynarray_ros.audio.capture_session import CaptureSession, NS_PER_S
from dynarray_ros.audio.capture_settings import capture_format, CaptureSettings, parse_device, parse_latency
from dynarray_ros.audio.input_survey import run_check
from dynarray_ros.audio.portaudio_input import PortAudioInput
from dynarray_ros.core.array_config import load_array_config
from dynarray_ros.core.diagnostics import Diagnostics
from dynarray_ros.core.tunables import check_settings, settings_with, tunable, tunables_of
from dynarray_ros.ros.codecs.audio import audio_to_pointcloud2
from dynarray_ros.ros.codecs.diagnostics import diagnostic_array
from dynarray_ros.ros.node_base import NodeBase
from dynarray_ros.ros.node_runner import run_node
from dynarray_ros.ros.settings_parameters import tunable_descriptor

# name, default, description of the parameters that are not numbers
TEXT_PARAMETERS = (
    ('array_file', '', 'array description YAML; empty = the installed config/array.yaml'),
    ('device', '', 'PortAudio input device: index, or a substring of its name (e.g. "pulse"); '
                   'empty = the default input device'),
    ('latency', 'high', 'PortAudio suggested input latency: "high", "low" or seconds'),
)
# parameters that may be given as a number or a word (device:=3 is an integer to rcl)
ANY_TYPE = ('device',)


@dataclass(frozen=True)
class PublisherSettings:
    """How the node publishes: the audio publisher's depth and the diagnostics period."""

    qos_depth: int = tunable(50, 'depth of the reliable audio publisher', lo=10, hi=100000)
    diagnostics_period: float = tunable(1.0, 'time between /diagnostics messages', 's', lo=0.05, hi=3600.0)

    def __post_init__(self):
        """Check every field against its declaration (the fields have no relations to check)."""
        check_settings(self)


def _number_descriptor(meta, default) -> ParameterDescriptor:
    # a float parameter accepts an integer on the command line (sample_rate:=11025 is an integer to rcl):
    # rclpy's type and range check is replaced by the settings' own check
    d = tunable_descriptor(meta, default)
    if isinstance(default, float):
        d.floating_point_range = []
        d.dynamic_typing = True
    return d


class AudioCapture(NodeBase):
    """Publishes the capture device's channels as ``audio`` packets (see the module docstring)."""

    def __init__(self, **kwargs):
        super().__init__('audio_capture', **kwargs)
        text = {name: self.declare_parameter(name, default, ParameterDescriptor(
            description=doc, read_only=True, dynamic_typing=name in ANY_TYPE)).value
            for name, default, doc in TEXT_PARAMETERS}
        capture = self._declare_settings(CaptureSettings)
        publishing = self._declare_settings(PublisherSettings)
        self.config = load_array_config(text['array_file'] or None)
        for w in self.config.warnings:
            self.get_logger().warning(f'array file {self.config.source}: {w}')
        fmt = capture_format(capture, self.config)
        device = PortAudioInput(parse_device(text['device']), fmt.channels, fmt.sample_rate,
                                fmt.packet_samples, parse_latency(text['latency']))
        label = text['device'] or 'default'
        self.names = list(fmt.names)
        qos = QoSProfile(depth=publishing.qos_depth, reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST)
        self.audio_pub = self.create_publisher(PointCloud2, 'audio', qos)
        # the session's own status (name and hardware id say which device), on the node clock
        self.diag = Diagnostics(f'{self.get_fully_qualified_name()}: audio capture',
                                hardware_id=f'device={label}')
        self.session = CaptureSession(capture, fmt, device, self.diag, self._now_ns, self._publish,
                                      self.get_logger(), ok=self.context.ok, device_label=label)
        self.diag_timer = self.start_diagnostics(publishing.diagnostics_period, wall_clock=False)
        self.start_worker(self.session.run, 'audio_capture_publisher')
        self.get_logger().info(
            f'audio_capture: {len(self.names)} microphones {self.names} from channels '
            f'{fmt.channel_index.tolist()} of {fmt.channels}, {fmt.sample_rate:g} Hz, '
            f'{fmt.packet_samples} samples/packet, device {label!r}, array file {self.config.source}')

    def _declare_settings(self, cls):
        """Declare a parameter per field of settings dataclass ``cls`` (same names); return the settings."""
        values = {name: self.declare_parameter(name, default, _number_descriptor(meta, default)).value
                  for name, default, meta in tunables_of(cls)}
        return settings_with(cls(), values)

    def _now_ns(self):
        return self.get_clock().now().nanoseconds

    def _publish(self, frames, stamp_ns):
        """Publish one packet (n_mics, samples); False when shutting down (the context went away)."""
        msg = audio_to_pointcloud2(frames, self.names, stamp_ns, self.config.base_frame)
        try:
            self.audio_pub.publish(msg)
        except Exception:  # noqa: B902
            if not self.context.ok():
                return False  # shutting down (SIGINT/SIGTERM): the context went away under us
            raise
        return True

    def publish_diagnostics(self):
        """Publish the session's status, on the node clock like its stamps."""
        now = self._now_ns()
        self.pub_diag.publish(diagnostic_array([self.session.status(now / NS_PER_S)], now))

    def destroy_node(self):
        """Stop the capture session and its thread (the stream is closed), then destroy the node."""
        self.session.stop()
        return super().destroy_node()


def main(args=None):
    """Run the node (``ros2 run dynarray_ros audio_capture``), or a ROS-free check (``--list-devices``)."""
    status = run_check(sys.argv[1:] if args is None else list(args))
    if status is not None:
        return status
    return run_node('audio_capture', AudioCapture, args)


if __name__ == '__main__':
    sys.exit(main())
