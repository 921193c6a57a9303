# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The paper's case played over DDS to the installed nodes at N x real time (bench helper).

The default scenario and array file (two robot microphones, two wireless ones, the 6 x 6 x 3 m grid at
0.1 m: 108 000 cells, 6 pairs), the robot standing at a tour stop with both markers in view. `render_case`
renders its audio packets (and, for a camera, its images); `CaseFeed` publishes them on the simulated
timeline paced against the wall clock at ``rate`` x real time, as the simulator would: odometry at
``odom_hz`` simulated Hz, audio packet ``n`` (stamped with its first sample, ``t0 + n T``) once it is
complete (``t0 + (n + 1) T``), and either ``microphone_table`` rows of the true wireless positions at
``table_hz`` or camera images (+ camera_info) at ``fps`` for a mic_localizer (from ``camera_node``, a
node of its own DDS participant as a camera driver's would be, when given). Packets and images are
cycled when more are offered than were rendered; stamps keep running. `CaseFeed.sources` records each
``source`` message: its stamp (ns) and the monotonic wall time it arrived.
"""

from pathlib import Path
import subprocess

import numpy as np

REPO = Path(__file__).resolve().parents[1]
#: tour time, s, of the robot's dwell at its first stop (both markers in view; cycled images join)
DWELL_S = 5.7
#: first stamp of the played timeline, s (an old recording's: no clock is involved)
T0 = 5_000_000.0
#: the wireless microphones' position covariance in the table, m^2 (1 cm per axis)
TABLE_COV = np.eye(3) * 1e-4


class Case:
    """A rendered case: ``cfg``, ``world``, ``pose`` (world<-base), ``packets``, ``images``, ``camera``."""

    def __init__(self, cfg, world, pose, packets, images, camera):
        self.cfg, self.world, self.pose, self.packets, self.images = cfg, world, pose, packets, images
        self.camera = camera
        self.period = cfg.packet_samples / cfg.sample_rate

    @property
    def source(self):
        """The true source position (3,) m."""
        return self.world.source_position()


def render_case(n_packets, n_images=0):
    """Render ``n_packets`` consecutive packets (and ``n_images`` 30 fps frames) of the dwell."""
    from dynarray_ros.core.array_config import load_array_config
    from dynarray_ros.simulation.simulation_scenario import (default_scenario_file, load_scenario,
                                                             SimulatedWorld)
    cfg = load_array_config(str(REPO / 'config' / 'array.yaml'))
    world = SimulatedWorld(load_scenario(default_scenario_file(), cfg), cfg)
    world.advance(DWELL_S)
    pose = world.base_transform()
    T = cfg.packet_samples / cfg.sample_rate
    packets = [world.render_audio(DWELL_S + k * T, cfg.packet_samples, pose) for k in range(n_packets)]
    images = [world.render_image(pose).gray.copy() for _ in range(n_images)]  # static: noise differs
    return Case(cfg, world, pose, packets, images, world.camera)


class CaseFeed:
    """Publishes a `Case` at ``rate`` x real time from an rclpy ``node`` (module docstring)."""

    def __init__(self, node, case, rate, odom_hz=30.0, table_hz=3.0, fps=0.0, camera_node=None):
        from geometry_msgs.msg import PointStamped
        from nav_msgs.msg import Odometry
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import CameraInfo, Image, PointCloud2
        self.node, self.case, self.rate = node, case, float(rate)
        self.odom_dt, self.table_dt = 1.0 / odom_hz, 1.0 / table_hz
        self.img_dt = 1.0 / fps if fps else 0.0
        reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.pubs = {'audio': node.create_publisher(PointCloud2, 'audio', reliable),
                     'odom': node.create_publisher(Odometry, 'odom', reliable)}
        if fps:
            camera = camera_node or node
            self.pubs['image_raw'] = camera.create_publisher(Image, 'image_raw', reliable)
            self.pubs['camera_info'] = camera.create_publisher(CameraInfo, 'camera_info', reliable)
        else:
            self.pubs['microphone_table'] = node.create_publisher(PointCloud2, 'microphone_table', reliable)
        self.sources = []   # (stamp ns, monotonic arrival s)
        self.published = {}  # packet stamp ns -> monotonic publication s
        node.create_subscription(PointStamped, 'source', self._on_source, reliable)
        self.n_audio = self._n_odom = self._n_table = self._n_img = 0

    def _on_source(self, msg):
        import time
        from dynarray_ros.ros.codecs.stamps import time_to_ns
        self.sources.append((time_to_ns(msg.header.stamp), time.monotonic()))

    def connected(self, topics=None):
        """Whether every publisher (or those of ``topics``) has a subscriber."""
        return all(p.get_subscription_count() > 0 for t, p in self.pubs.items()
                   if topics is None or t in topics)

    def publish_until(self, sim_t):
        """Publish every message due at simulated time ``sim_t`` s (from ``T0``) not yet published."""
        import time
        from dynarray_ros.ros.codecs.audio import audio_to_pointcloud2
        from dynarray_ros.ros.codecs.camera_info import camera_to_camera_info
        from dynarray_ros.ros.codecs.image import pixels_to_image
        from dynarray_ros.ros.codecs.microphone_table import microphone_table, MicrophoneRow
        from dynarray_ros.ros.codecs.odometry import transform_to_odometry
        from dynarray_ros.ros.codecs.stamps import seconds_to_time, time_to_ns
        c, cfg = self.case, self.case.cfg
        while self._n_odom * self.odom_dt <= sim_t:
            self.pubs['odom'].publish(transform_to_odometry(c.pose, 0.0, 0.0, cfg.world_frame, cfg.base_frame,
                                                            T0 + self._n_odom * self.odom_dt))
            self._n_odom += 1
        if 'microphone_table' in self.pubs:
            while self._n_table * self.table_dt <= sim_t:
                rows = [MicrophoneRow(m.channel, np.asarray(m.position, float), TABLE_COV, 0.0)
                        for m in c.world.scenario.wireless]
                self.pubs['microphone_table'].publish(microphone_table(rows, cfg.world_frame,
                                                                       T0 + self._n_table * self.table_dt))
                self._n_table += 1
        while self.img_dt and (self._n_img + 0.5) * self.img_dt <= sim_t:
            stamp = T0 + (self._n_img + 0.5) * self.img_dt
            self.pubs['camera_info'].publish(camera_to_camera_info(c.camera, stamp))
            self.pubs['image_raw'].publish(pixels_to_image(c.images[self._n_img % len(c.images)], 'mono8',
                                                           cfg.camera.frame, stamp))
            self._n_img += 1
        while (self.n_audio + 1) * c.period <= sim_t:
            stamp = T0 + self.n_audio * c.period
            frames = c.packets[self.n_audio % len(c.packets)]
            self.pubs['audio'].publish(audio_to_pointcloud2(frames, c.world.channel_names, stamp,
                                                            cfg.base_frame))
            self.published[time_to_ns(seconds_to_time(stamp))] = time.monotonic()
            self.n_audio += 1

    def play(self, n_packets, spin):
        """Play until ``n_packets`` packets were published, paced at ``rate``; ``spin(timeout)`` between."""
        import time
        start = time.monotonic()
        while self.n_audio < n_packets:
            sim_t = (time.monotonic() - start) * self.rate
            self.publish_until(min(sim_t, n_packets * self.case.period))
            next_t = min((self.n_audio + 1) * self.case.period, self._n_odom * self.odom_dt,
                         (self._n_img + 0.5) * self.img_dt if self.img_dt else np.inf)
            spin(max(0.0, start + next_t / self.rate - time.monotonic()))
        return time.monotonic() - start


def packet_latencies(feed, after):
    """Per packet published after monotonic ``after``: s to the first ``source`` of its stamp or later."""
    sources = sorted(feed.sources, key=lambda s: s[1])
    out, unmatched = [], 0
    for stamp, published in sorted(feed.published.items()):
        if published < after:
            continue
        first = next((t for s, t in sources if s >= stamp and t >= published), None)
        if first is None:
            unmatched += 1
        else:
            out.append(first - published)
    return np.array(out), unmatched


def stop_nodes(procs, timeout_s=10.0):
    """Stop node processes: SIGINT to all, then wait ``timeout_s`` s for each, killing one that stays."""
    for p in procs:
        p.send_signal(subprocess.signal.SIGINT)
    for p in procs:
        try:
            p.wait(timeout_s)
        except subprocess.TimeoutExpired:
            p.kill()
