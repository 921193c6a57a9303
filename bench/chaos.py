# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Chaos soak: the installed nodes at 2x real time with the camera while a chaos publisher attacks every input.

Starts ``source_localizer``, ``mic_localizer`` and ``simulator`` from ``<install>/dynarray_ros/lib/
dynarray_ros`` as separate processes (loopback discovery, their own ``ROS_DOMAIN_ID``) twice: a clean run,
then a chaos run of the same simulated length (the simulator's ``max_duration``) and the same scenario seed.
In the chaos run a node in this process injects, at seeded random wall times, one fault at a time from
``KINDS`` (a shuffled round of every kind, repeated, so each kind comes equally often): future and past
stamps on every input, stamp loops (a replay jumping back: ``LOOP_MESSAGES`` consistent messages
``LOOP_BACK_S`` behind), duplicate stamps, oversize audio packets and images, hostile markers, hostile
``microphone_table`` rows and camera_info changes. Each injection copies the newest real message of its
topic (serialised round trip) and changes what the fault needs.

Reported:

- injections by kind with counts;
- recovery time of each injection: wall time from the injection to the first ``source`` message received
  after it whose packet stamp is newer than the newest audio stamp at the injection and which lies within
  ``NEAR_M`` of the scenario's source (median, max, per kind); an injection without such a ``source``
  before the run ends counts as not recovered;
- final error: the median distance of the ``source`` messages of the last ``FINAL_FRACTION`` of the
  simulated time from the true source, chaos run and clean run;
- resident memory (VmRSS from ``/proc/<pid>/status``, sampled every ``RSS_PERIOD_S``) of each node: start
  (first sample), max, end, against the budget: the clean run's peak plus ``RSS_ALLOWANCE_MIB``;
- the machine line (``bench/machine_line.py``).

Usage: ``python bench/chaos.py [--minutes 10] [--rate-factor 2] [--seed 1] [--domain-id 205]
[--install install] [--json out/chaos/chaos.json]``; ``--minutes`` is the simulated time divided by the rate
factor (the wall time of each run when the machine keeps the rate). Exit status 0 when every injection
recovered within ``--bound``, the final errors agree within ``--error-tolerance`` and RSS stayed within
budget, 1 otherwise.
"""

import argparse
import json
import os
from pathlib import Path
import random
import signal
import statistics
import subprocess
import sys
import threading
import time

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine_line import machine_line  # noqa: E402
from soak import rss_kib  # noqa: E402

NODES = ('source_localizer', 'mic_localizer', 'simulator')
#: m: a ``source`` this close to the true source is a good one (the standing robot's error is ~0.1 m, a
#: driving robot's early estimates a few tenths)
NEAR_M = 0.75
#: s: how far a "future" stamp lies ahead (years: an unset or corrupt clock)
FUTURE_S = 1.0e8
#: s: how far a "past" stamp lies behind (far beyond every window kept)
PAST_S = 3600.0
#: s: how far a looping replay jumps back (more than time_jump 5 s and the 30 s of odometry kept)
LOOP_BACK_S = 60.0
#: messages of a loop: one more than time_confirm (3), so that the loop is taken as a new timeline
LOOP_MESSAGES = 4
#: samples per channel of an oversize audio packet: 2**19 float32 x 4 channels = 8 MiB > max_packet_bytes
OVERSIZE_SAMPLES = 1 << 19
#: pixels per side of an oversize mono8 image: 6000**2 = 36 MB > max_image_bytes 32 MiB
OVERSIZE_SIDE = 6000
#: markers in a hostile array: 10 000 (2.5 MB serialised, far above max_markers x 1024 bytes)
HUGE_MARKERS = 10000
#: fraction of the simulated time at the end whose ``source`` messages give the final error
FINAL_FRACTION = 0.2
#: s since the epoch: the simulator's stamp of simulated t = 0 (fixed: both runs see the same stamps)
START_TIME_S = 1.8e9
#: s: wall time after the simulator's start of the first RSS sample (every node is up and subscribed)
RSS_START_S = 5.0
#: s: wall time between two RSS samples
RSS_PERIOD_S = 1.0
#: MiB over the clean run's peak a node may reach under chaos: the fusion queue's byte budget
#: (queue_bytes 64 MiB) plus the middleware's receive pool grown to the largest refused message
#: (36 MB images, 8 MiB packets) and its copy while it is read; the simulator's own RSS swings by
#: 40-70 MiB between one-second samples (a clean run: peak 268, end 226 MiB; a CI chaos run: peak 382,
#: end 309 MiB against a clean peak of 312), so a single sample's swing is not taken for growth
RSS_ALLOWANCE_MIB = {'source_localizer': 160.0, 'mic_localizer': 160.0, 'simulator': 128.0}

TOPICS = ('audio', 'odom', 'image_raw', 'camera_info', 'microphones', 'microphone_table',
          'microphones_progress')
#: every fault: kind -> (topic, what is done); the topic's newest real message is the template
KINDS = {
    'audio future stamp': ('audio', 'future'), 'audio past stamp': ('audio', 'past'),
    'audio stamp loop': ('audio', 'loop'), 'audio duplicate stamp': ('audio', 'duplicate'),
    'audio oversize': ('audio', 'oversize'),
    'odom future stamp': ('odom', 'future'), 'odom past stamp': ('odom', 'past'),
    'odom stamp loop': ('odom', 'loop'), 'odom duplicate stamp': ('odom', 'duplicate'),
    'image future stamp': ('image_raw', 'future'), 'image past stamp': ('image_raw', 'past'),
    'image stamp loop': ('image_raw', 'loop'), 'image duplicate stamp': ('image_raw', 'duplicate'),
    'image oversize': ('image_raw', 'oversize'),
    'camera_info future stamp': ('camera_info', 'future'), 'camera_info past stamp': ('camera_info', 'past'),
    'camera_info K = 0': ('camera_info', 'zero_k'), 'camera_info other size': ('camera_info', 'other_size'),
    'microphones future stamp': ('microphones', 'future'), 'microphones past stamp': ('microphones', 'past'),
    'microphones robot-mounted names': ('microphones', 'robot_names'),
    'microphones id 0 empty text': ('microphones', 'unnamed'),
    'microphones 10 000 markers': ('microphones', 'huge'),
    'microphone_table future stamp': ('microphone_table', 'future'),
    'microphone_table past stamp': ('microphone_table', 'past'),
    'microphone_table robot channel row': ('microphone_table', 'robot_row'),
    'microphone_table NaN row': ('microphone_table', 'nan_row'),
    'microphone_table negative age row': ('microphone_table', 'negative_age'),
    'microphones_progress future stamp': ('microphones_progress', 'future'),
    'microphones_progress past stamp': ('microphones_progress', 'past'),
    'microphones_progress stamp loop': ('microphones_progress', 'loop'),
    'microphones_progress duplicate stamp': ('microphones_progress', 'duplicate'),
}


def schedule(kinds, n_rounds, rng):
    """Return the injection order: ``n_rounds`` rounds, each every kind once in a shuffled order."""
    order = []
    for _ in range(n_rounds):
        round_ = list(kinds)
        rng.shuffle(round_)
        order += round_
    return order


def recovery_times(injections, sources, near_m, truth):
    """
    Recovery time (wall s) of each injection, None when no good ``source`` followed.

    ``injections``: ``(wall, audio_stamp_ns, kind)``; ``sources``: ``(wall, stamp_ns, position (3,))``
    in receive order. The first ``source`` received after the injection, of a packet stamped after the
    newest audio stamp at the injection and within ``near_m`` of ``truth``, ends it.
    """
    good = [(w, ns) for w, ns, p in sources if np.linalg.norm(np.asarray(p) - truth) <= near_m]
    out = []
    for wall, stamp_ns, _ in injections:
        out.append(next((w - wall for w, ns in good if w >= wall and ns > stamp_ns), None))
    return out


def final_error(sources, truth, fraction):
    """Median distance (m) of the ``source`` messages of the last ``fraction`` of their stamp span."""
    if not sources:
        return float('nan')
    stamps = np.array([ns for _, ns, _ in sources], dtype=float)
    start = stamps.max() - fraction * (stamps.max() - stamps.min())
    errors = [float(np.linalg.norm(np.asarray(p) - truth)) for _, ns, p in sources if ns >= start]
    return float(statistics.median(errors))


class ChaosNode:
    """rclpy node on a private context: listens to every input and ``source``, injects faults on demand."""

    def __init__(self, domain_id, config):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        self.rclpy = rclpy
        self.cfg = config
        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx, domain_id=domain_id)
        self.node = rclpy.create_node('chaos_publisher', context=self.ctx)
        self.types = _message_types()
        self.lock = threading.Lock()
        self.latest = {}
        self.injected = {t: set() for t in TOPICS}   # stamps (ns) this node published, per topic
        self.newest_audio_ns = 0
        self.sources = []
        reliable = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        for topic in TOPICS:
            # images: best effort would also match, reliable keeps the template current
            self.node.create_subscription(self.types[topic], topic, self._keeper(topic), reliable)
        self.node.create_subscription(self.types['source'], 'source', self._on_source, reliable)
        self.pubs = {t: self.node.create_publisher(self.types[t], t, reliable) for t in TOPICS}
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self):
        while self.ctx.ok():
            try:
                self.executor.spin_once(timeout_sec=0.1)
            except Exception:  # noqa: BLE001 - shutdown races
                if not self.ctx.ok():
                    return
                raise

    def _keeper(self, topic):
        from dynarray_ros.ros.codecs.stamps import time_to_ns

        def keep(msg):
            ns = _stamp_ns(msg)
            with self.lock:
                if ns in self.injected[topic]:
                    return                  # this node's own injection: never a template, never "newest"
                self.latest[topic] = msg
                if topic == 'audio':
                    self.newest_audio_ns = max(self.newest_audio_ns, time_to_ns(msg.header.stamp))
        return keep

    def _on_source(self, msg):
        from dynarray_ros.ros.codecs.stamps import time_to_ns
        with self.lock:
            self.sources.append((time.monotonic(), time_to_ns(msg.header.stamp),
                                 (msg.point.x, msg.point.y, msg.point.z)))

    def subscribers(self, topic):
        return self.node.count_subscribers(topic)

    def ready(self):
        """Tell whether a template of every input has arrived."""
        with self.lock:
            return all(t in self.latest for t in TOPICS)

    def inject(self, kind):
        """Publish the fault ``kind``; returns ``(wall, newest audio stamp ns, kind)``."""
        topic, fault = KINDS[kind]
        with self.lock:
            template = self.latest.get(topic)
            stamp_ns = self.newest_audio_ns
        wall = time.monotonic()
        for msg in _faulty_messages(template, topic, fault, self.cfg, self.types[topic]):
            with self.lock:
                self.injected[topic].add(_stamp_ns(msg))
            self.pubs[topic].publish(msg)
        return wall, stamp_ns, kind

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.ctx.try_shutdown()
        self.thread.join(timeout=2.0)


def _message_types():
    from geometry_msgs.msg import PointStamped
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import CameraInfo, Image, PointCloud2
    from std_msgs.msg import Header
    from visualization_msgs.msg import MarkerArray
    return {'audio': PointCloud2, 'odom': Odometry, 'image_raw': Image, 'camera_info': CameraInfo,
            'microphones': MarkerArray, 'microphone_table': PointCloud2, 'microphones_progress': Header,
            'source': PointStamped}


def _copy(msg, msg_type):
    from rclpy.serialization import deserialize_message, serialize_message
    return deserialize_message(serialize_message(msg), msg_type)


def _stamp_ns(msg):
    """Header stamp of ``msg`` in ns (a MarkerArray's first marker's; a Header's own)."""
    from dynarray_ros.ros.codecs.stamps import time_to_ns
    if hasattr(msg, 'markers'):
        return time_to_ns(msg.markers[0].header.stamp) if msg.markers else 0
    return time_to_ns(msg.header.stamp if hasattr(msg, 'header') else msg.stamp)


def _stamp_of(msg):
    """Header stamp of ``msg`` in s."""
    return _stamp_ns(msg) * 1e-9


def _restamped(msg, msg_type, t):
    """Return a copy of ``msg`` stamped ``t`` s (every marker of a MarkerArray)."""
    from dynarray_ros.ros.codecs.stamps import seconds_to_time
    out = _copy(msg, msg_type)
    stamp = seconds_to_time(t)
    if hasattr(out, 'markers'):
        for m in out.markers:
            m.header.stamp = stamp
    elif hasattr(out, 'header'):
        out.header.stamp = stamp
    else:
        out.stamp = stamp
    return out


def _period(topic, cfg):
    """Return the stamp time (s) between two consecutive messages of ``topic`` (a loop's spacing)."""
    return {'audio': cfg.packet_samples / cfg.sample_rate, 'odom': 1.0 / 30.0}.get(topic, 1.0 / 3.0)


def _faulty_messages(template, topic, fault, cfg, msg_type):
    """Return the messages of one injection (none when no template of ``topic`` has arrived yet)."""
    if template is None:
        return []
    t = _stamp_of(template)
    if fault == 'future':
        return [_restamped(template, msg_type, t + FUTURE_S)]
    if fault == 'past':
        return [_restamped(template, msg_type, t - PAST_S)]
    if fault == 'loop':
        step = _period(topic, cfg)
        return [_restamped(template, msg_type, t - LOOP_BACK_S + k * step) for k in range(LOOP_MESSAGES)]
    if fault == 'duplicate':
        return [_copy(template, msg_type)]
    return [_hostile(template, topic, fault, cfg, msg_type, t)]


def _hostile(template, topic, fault, cfg, msg_type, t):
    """Return one hostile message of ``fault`` built from ``template`` (stamped ``t`` s)."""
    from sensor_msgs.msg import Image
    from visualization_msgs.msg import Marker, MarkerArray

    from dynarray_ros.ros.codecs.audio import audio_to_pointcloud2
    from dynarray_ros.ros.codecs.microphones import microphone_marker
    from dynarray_ros.ros.codecs.stamps import seconds_to_time
    robot = [m for m in cfg.microphones if m.mount == 'robot']
    if topic == 'audio':
        names = [f.name for f in template.fields]
        frames = np.zeros((len(names), OVERSIZE_SAMPLES), dtype=np.float32)
        # half a packet after the newest: refused unread, it takes no stamp a real packet will carry
        return audio_to_pointcloud2(frames, names, t + 0.5 * _period('audio', cfg), template.header.frame_id)
    if topic == 'image_raw':
        img = Image(height=OVERSIZE_SIDE, width=OVERSIZE_SIDE, encoding='mono8', step=OVERSIZE_SIDE,
                    data=bytes(OVERSIZE_SIDE * OVERSIZE_SIDE))
        img.header = template.header
        return img
    if topic == 'camera_info':
        out = _copy(template, msg_type)
        if fault == 'zero_k':
            out.k = [0.0] * 9
        else:
            out.width, out.height = out.width // 2, out.height // 2
        return out
    if topic == 'microphones':
        if fault == 'robot_names':
            return MarkerArray(markers=[microphone_marker(m.name, m.channel, [4.0, -3.0, 0.2], 0.001,
                                                          cfg.world_frame, t) for m in robot])
        if fault == 'unnamed':
            unset = Marker(ns='microphones', action=Marker.ADD, type=Marker.SPHERE)   # id 0, empty text
            unset.header.frame_id = cfg.world_frame
            unset.header.stamp = seconds_to_time(t)
            unset.pose.position.x, unset.scale.x = 4.0, 0.003
            return MarkerArray(markers=[unset])
        wireless = next(m for m in cfg.microphones if m.mount != 'robot')
        return MarkerArray(markers=[microphone_marker(wireless.name, wireless.channel, [0.0, 0.0, 1.0], 0.01,
                                                      cfg.world_frame, t) for _ in range(HUGE_MARKERS)])
    return _hostile_table(template, fault, robot, cfg, t)


def _hostile_table(template, fault, robot, cfg, t):
    """Return the newest real table with one hostile row: a robot channel added, a row made NaN or age < 0."""
    from dynarray_ros.ros.codecs.microphone_table import (microphone_table, microphone_table_rows,
                                                          MicrophoneRow)
    from dynarray_ros.ros.codecs.stamps import seconds_to_time
    rows = microphone_table_rows(template)
    if fault == 'robot_row':
        rows.append(MicrophoneRow(robot[0].channel, np.array([4.0, -3.0, 0.2]), np.eye(3) * 1e-6, 0.0))
    elif rows:
        r = rows[0]
        if fault == 'nan_row':
            rows[0] = MicrophoneRow(r.channel, np.full(3, np.nan), r.covariance, r.age)
        else:
            rows[0] = MicrophoneRow(r.channel, r.position, r.covariance, -1.0)
    return microphone_table(rows, template.header.frame_id, seconds_to_time(t))


class NodeSet:
    """The three installed nodes as separate processes (``ros2 run`` style), logs into ``logs``."""

    def __init__(self, install, logs, params, env):
        self.lib = install / 'dynarray_ros' / 'lib' / 'dynarray_ros'
        self.setup = install / 'setup.bash'
        self.logs, self.params, self.env = logs, params, env
        self.procs = {}

    def start(self, name):
        args = ' '.join(f'-p {k}:={v}' for k, v in self.params.get(name, {}).items())
        cmd = f'source {self.setup} && exec {self.lib / name} --ros-args {args}'
        log = open(self.logs / f'{name}.log', 'w')
        self.procs[name] = (subprocess.Popen(['bash', '-c', cmd], stdout=log, stderr=subprocess.STDOUT,
                                             env=self.env, start_new_session=True), log)

    def pid(self, name):
        return self.procs[name][0].pid

    def exited(self):
        return {n: p.poll() for n, (p, _) in self.procs.items() if p.poll() is not None}

    def stop(self):
        """SIGINT every process (a clean shutdown), SIGKILL what is left after 15 s; returns exit codes."""
        for p, _ in self.procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        codes = {}
        for name, (p, log) in self.procs.items():
            try:
                codes[name] = p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
                codes[name] = p.wait()
            log.close()
        return codes


def run_once(args, chaos, logs):
    """
    One run: start the nodes, optionally inject, until the simulator ends; returns its figures.

    ``chaos``: inject faults (True) or only watch (the clean run).
    """
    from dynarray_ros.core.array_config import load_array_config
    from dynarray_ros.simulation.simulation_scenario import default_scenario_file, load_scenario
    cfg = load_array_config(None)
    truth = np.asarray(load_scenario(default_scenario_file(), cfg).source.position, dtype=float)
    simulated_s = 60.0 * args.minutes * args.rate_factor
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_DOMAIN_ID=str(args.domain_id),
               PYTHONUNBUFFERED='1', OPENBLAS_NUM_THREADS='1', OMP_NUM_THREADS='1', MKL_NUM_THREADS='1')
    logs.mkdir(parents=True, exist_ok=True)
    params = {'simulator': {'rate_factor': float(args.rate_factor), 'wait_for_subscribers': 120.0,
                            'min_subscribers': 2, 'max_duration': simulated_s, 'start_time': START_TIME_S},
              'source_localizer': {'evidence_period': 0.0}}
    nodes = NodeSet(args.install, logs, params, env)
    watch = ChaosNode(args.domain_id, cfg)
    rng = random.Random(args.seed)
    injections, rss = [], {n: [] for n in NODES}
    try:
        nodes.start('source_localizer')
        nodes.start('mic_localizer')
        deadline = time.monotonic() + 120.0
        while not (watch.subscribers('audio') >= 1 and watch.subscribers('image_raw') >= 1):
            if time.monotonic() > deadline:
                raise RuntimeError('the nodes did not subscribe within 120 s')
            time.sleep(0.5)
        nodes.start('simulator')
        order = schedule(list(KINDS), args.rounds or 10 ** 6, rng)
        wall_start = time.monotonic()
        next_inject, next_rss = None, wall_start + RSS_START_S
        limit = wall_start + 60.0 * args.minutes * args.max_slowdown + 120.0
        while 'simulator' not in nodes.exited() and time.monotonic() < limit:
            now = time.monotonic()
            if now >= next_rss:
                for n in NODES:
                    rss[n].append(rss_kib(nodes.pid(n)))
                next_rss = now + RSS_PERIOD_S
            with watch.lock:
                simulated_now = watch.newest_audio_ns * 1e-9 - START_TIME_S
            quiet = simulated_now > simulated_s - args.quiet * args.rate_factor
            if chaos and watch.ready() and order and not quiet:
                if next_inject is None:
                    next_inject = now + args.settle
                elif now >= next_inject:
                    injections.append(watch.inject(order.pop(0)))
                    next_inject = now + rng.uniform(*args.gap)
            time.sleep(0.05)
        time.sleep(args.drain)          # the fusion node's queue empties
        for n in NODES[:2]:
            rss[n].append(rss_kib(nodes.pid(n)))
        crashed = {n: c for n, c in nodes.exited().items() if n != 'simulator' or c != 0}
    finally:
        codes = nodes.stop()
        with watch.lock:
            sources = list(watch.sources)
        watch.close()
    rec = recovery_times(injections, sources, args.near, truth)
    return {'injections': injections, 'recovery_s': rec, 'sources': len(sources),
            'final_error_m': final_error(sources, truth, FINAL_FRACTION), 'rss_kib': rss,
            'crashed_early': crashed, 'exit_codes': codes, 'wall_s': time.monotonic() - wall_start}


def _rss_line(name, samples):
    s = [v / 1024.0 for v in samples if v]
    return (s[0], max(s), s[-1]) if s else (float('nan'),) * 3


def report(clean, chaos, args):
    """Print the report; returns True when the chaos run passed (module docstring)."""
    print(machine_line())
    counts = {}
    per_kind = {}
    for (_, _, kind), r in zip(chaos['injections'], chaos['recovery_s']):
        counts[kind] = counts.get(kind, 0) + 1
        per_kind.setdefault(kind, []).append(r)
    simulated = 60 * args.minutes * args.rate_factor
    print(f'chaos soak: {args.minutes:g} min at {args.rate_factor:g}x ({simulated:g} simulated s), seed '
          f'{args.seed}; wall: clean {clean["wall_s"]:.0f} s, chaos {chaos["wall_s"]:.0f} s')
    print(f'{len(chaos["injections"])} injections, recovery bound {args.bound:g} s:')
    print(f'  {"kind":40s} {"n":>3s} {"median s":>9s} {"max s":>7s} {"unrecovered":>11s}')
    for kind in KINDS:
        rs = per_kind.get(kind, [])
        done = [r for r in rs if r is not None]
        med = f'{statistics.median(done):.2f}' if done else '-'
        mx = f'{max(done):.2f}' if done else '-'
        print(f'  {kind:40s} {len(rs):3d} {med:>9s} {mx:>7s} {len(rs) - len(done):11d}')
    done = [r for r in chaos['recovery_s'] if r is not None]
    unrecovered = len(chaos['recovery_s']) - len(done)
    if done:
        print(f'  all: median {statistics.median(done):.2f} s, max {max(done):.2f} s, '
              f'{unrecovered} unrecovered')
    recovered_ok = bool(done) and unrecovered == 0 and max(done) <= args.bound
    e_clean, e_chaos = clean['final_error_m'], chaos['final_error_m']
    error_ok = abs(e_chaos - e_clean) <= args.error_tolerance
    print(f'final error (median over the last {FINAL_FRACTION:.0%} of the stamps): chaos {e_chaos:.3f} m, '
          f'clean {e_clean:.3f} m (tolerance {args.error_tolerance:g} m); sources: chaos {chaos["sources"]}, '
          f'clean {clean["sources"]}')
    rss_ok = True
    for n in NODES:
        c0, cmax, c1 = _rss_line(n, clean['rss_kib'][n])
        s0, smax, s1 = _rss_line(n, chaos['rss_kib'][n])
        budget = cmax + RSS_ALLOWANCE_MIB[n]
        rss_ok &= smax <= budget
        print(f'RSS {n}: chaos start {s0:.0f} / max {smax:.0f} / end {s1:.0f} MiB; clean {c0:.0f} / '
              f'{cmax:.0f} / {c1:.0f} MiB; budget {budget:.0f} MiB (clean peak + {RSS_ALLOWANCE_MIB[n]:g})')
    crashed = chaos['crashed_early'] or clean['crashed_early']
    if crashed:
        print(f'nodes exited early: {crashed}')
    print(f'exit codes: chaos {chaos["exit_codes"]}, clean {clean["exit_codes"]}')
    ok = recovered_ok and error_ok and rss_ok and not crashed
    print('PASS' if ok else 'FAIL')
    return ok


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--minutes', type=float, default=10.0, help='simulated time / rate factor, per run')
    ap.add_argument('--rate-factor', type=float, default=2.0)
    ap.add_argument('--seed', type=int, default=1, help='the injections\' kinds and times')
    ap.add_argument('--domain-id', type=int, default=205)
    ap.add_argument('--install', type=Path, default=REPO / 'install', help='colcon install base')
    ap.add_argument('--logs', type=Path, default=REPO / 'out' / 'chaos', help='node logs go here')
    ap.add_argument('--json', type=Path, default=None, help='also write the figures as JSON')
    ap.add_argument('--gap', type=float, nargs=2, default=(2.0, 6.0), metavar=('MIN', 'MAX'),
                    help='wall s between two injections, uniform')
    ap.add_argument('--settle', type=float, default=15.0, help='wall s after the first inputs before chaos')
    ap.add_argument('--rounds', type=int, default=0, help='rounds of every kind (0: until the run ends)')
    ap.add_argument('--bound', type=float, default=15.0, help='recovery bound, wall s')
    ap.add_argument('--near', type=float, default=NEAR_M, help='m from the truth for a good source')
    ap.add_argument('--error-tolerance', type=float, default=0.15, help='m, chaos vs clean final error')
    ap.add_argument('--quiet', type=float, default=20.0,
                    help='wall s at the end of the simulated time without injections (recovery is measured)')
    ap.add_argument('--drain', type=float, default=5.0, help='wall s after the simulator ended')
    ap.add_argument('--max-slowdown', type=float, default=3.0,
                    help='a run is cut after this many times its nominal wall time')
    return ap.parse_args(argv)


def main(argv=None):
    args = parse_args(argv)
    print(machine_line())
    clean = run_once(args, chaos=False, logs=args.logs / 'clean')
    chaos = run_once(args, chaos=True, logs=args.logs / 'chaos')
    ok = report(clean, chaos, args)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({'clean': clean, 'chaos': chaos}, indent=1, default=str))
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
