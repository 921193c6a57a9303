# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Soak benchmark: the installed simulator at N x real time through the full graph for a while.

Starts ``source_localizer``, ``mic_localizer`` and ``simulator`` from
``<install>/dynarray_ros/lib/dynarray_ros`` as separate processes (as ``ros2 run`` would), with
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and their own ``ROS_DOMAIN_ID``, plus a monitor node in this
process, and reports:

- packets: ``audio`` messages published (from the stamps the monitor received: the simulator's
  stamps are contiguous, so ``(last - first) / packet duration + 1`` is what it published once the
  graph was connected; ``stream_health.AudioStreamMonitor`` on the monitor side counts any gap), counted
  by the monitor, and received / processed (``packets used`` + ``packets not used``) / dropped by the
  source_localizer (its /diagnostics after the simulator stopped and its queue drained): they must all
  be equal.  The simulator's own ``audio packets`` counter is shown as of its last /diagnostics
  (published once per second, so it can trail by up to a second of packets);
- latency from audio to ``source``: for every ``source`` message (stamped with its packet's stamp) the
  monitor's wall-clock (monotonic) receive time of the ``source`` minus the monitor's receive time of the
  ``audio`` packet with that stamp.  Both instants are taken by one clock in one process, so the
  simulated clock (running N x faster) never enters; the packet's own transport delay simulator ->
  monitor (sub-millisecond on loopback) is not counted, the fusion node's queueing, processing and the
  ``source`` transport are.  Median and p99 over the run (``source`` is only published for packets whose
  best cluster passes the threshold, so early packets may have none);
- resident memory (VmRSS of ``/proc/<pid>/status``) of each node after start-up, after warm-up (the first
  ``source`` + ``--warmup`` s, when the lookups are built) and at the end; growth beyond 10 % from warm-up
  to the end fails the run.

- CPU time (user + system, ``/proc/<pid>/stat``) each node used per audio packet, from 5 s after the
  simulator's start to the end (the simulator's own rendering, the camera pipeline and the fusion).

Usage: ``python bench/soak.py [--minutes 10] [--rate-factor 5] [--install install] [--domain-id 19]
[--blas-threads 1]``.
Exit status 0 when the counts agree and memory growth is within 10 %, 1 otherwise.
"""

import argparse
import json
import os
from pathlib import Path
import signal
import statistics
import subprocess
import sys
import threading
import time

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine_line import machine_line  # noqa: E402

from dynarray_ros.audio.stream_health import AudioStreamMonitor  # noqa: E402
NODES = ('source_localizer', 'mic_localizer', 'simulator')


def rss_kib(pid):
    """Return the resident memory (VmRSS) of a process in KiB, or None when it is gone."""
    try:
        with open(f'/proc/{pid}/status') as f:
            for line in f:
                if line.startswith('VmRSS:'):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def cpu_seconds(pid):
    """Return the user + system CPU time (s) a process has used so far, or None when it is gone."""
    try:
        with open(f'/proc/{pid}/stat') as f:
            fields = f.read().rsplit(')', 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')  # utime, stime in ticks


def percentile(values, q):
    """Return the ``q`` quantile (0..1) of ``values`` by linear interpolation between order statistics."""
    v = sorted(values)
    if not v:
        return float('nan')
    pos = q * (len(v) - 1)
    lo = int(pos)
    hi = min(lo + 1, len(v) - 1)
    return v[lo] + (v[hi] - v[lo]) * (pos - lo)


class Monitor:
    """rclpy node counting ``audio``, timing ``source`` and keeping the latest /diagnostics of each node."""

    def __init__(self):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PointStamped
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import PointCloud2

        from dynarray_ros.ros.codecs.diagnostics import diagnostic_values
        from dynarray_ros.ros.codecs.stamps import time_to_ns

        rclpy.init()
        self.rclpy = rclpy
        self.time_to_ns = time_to_ns
        self.diagnostic_values = diagnostic_values
        self.node = rclpy.create_node('soak_monitor')
        self.lock = threading.Lock()
        self.audio_wall = {}        # stamp ns -> monotonic receive time
        self.n_audio = 0
        self.latencies = []
        self.unmatched_sources = 0
        self.first_source = None
        self.diag = {}
        self.stream = None
        self.first_stamp = None
        self.last_stamp = None
        self.packet_s = None
        qos = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=500)
        self.node.create_subscription(PointCloud2, 'audio', self._on_audio, qos)
        self.node.create_subscription(PointStamped, 'source', self._on_source, 100)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 100)
        self.executor = rclpy.executors.SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self):
        while self.rclpy.ok():
            try:
                self.executor.spin_once(timeout_sec=0.1)
            except Exception:  # noqa: BLE001 - shutdown races
                if not self.rclpy.ok():
                    return
                raise

    def _on_audio(self, msg):
        now = time.monotonic()
        ns = self.time_to_ns(msg.header.stamp)
        with self.lock:
            self.n_audio += 1
            # keyed by microsecond: the fusion node's stamps pass through float seconds (0.2 us resolution)
            self.audio_wall[(ns + 500) // 1000] = now
            if self.stream is None:
                from dynarray_ros.core.array_config import load_array_config
                cfg = load_array_config(os.environ.get('SOAK_ARRAY_FILE') or None)
                self.stream = AudioStreamMonitor(cfg.sample_rate, cfg.packet_samples)
                self.packet_s = cfg.packet_samples / cfg.sample_rate
                self.first_stamp = ns
            self.last_stamp = ns
            self.stream.check(ns * 1e-9, msg.width)

    def _on_source(self, msg):
        now = time.monotonic()
        with self.lock:
            us = (self.time_to_ns(msg.header.stamp) + 500) // 1000
            t = next((self.audio_wall[k] for k in (us, us - 1, us + 1) if k in self.audio_wall), None)
            if t is None:
                self.unmatched_sources += 1
                return
            self.latencies.append(now - t)
            if self.first_source is None:
                self.first_source = now

    def _on_diag(self, msg):
        with self.lock:
            for st in msg.status:
                self.diag[st.name] = (self.diagnostic_values(st), st.message, time.monotonic())

    def values(self, node):
        """Latest /diagnostics key/values of ``node`` (by its status name suffix)."""
        with self.lock:
            for name, (vals, _, _) in self.diag.items():
                if name.endswith(f': {node}'):
                    return dict(vals)
        return {}

    def subscribers(self, topic):
        return self.node.count_subscribers(topic)

    def close(self):
        self.node.destroy_node()
        self.rclpy.try_shutdown()
        self.thread.join(timeout=2.0)


def _count(vals, key):
    try:
        return int(vals.get(key, 0))
    except ValueError:
        return 0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--minutes', type=float, default=10.0, help='wall minutes of simulated audio')
    ap.add_argument('--rate-factor', type=float, default=5.0)
    ap.add_argument('--install', type=Path, default=REPO / 'install', help='colcon install base')
    ap.add_argument('--domain-id', type=int, default=19)
    ap.add_argument('--warmup', type=float, default=20.0,
                    help='wall s after the first source before the reference memory sample')
    ap.add_argument('--drain-timeout', type=float, default=120.0)
    ap.add_argument('--logs', type=Path, default=REPO / 'out' / 'soak', help='node logs go here')
    ap.add_argument('--json', type=Path, default=None, help='also write the figures as JSON')
    ap.add_argument('--max-image-lag', type=float, default=0.0,
                    help="mic_localizer's max_image_lag (wall s; 0: process every image however late)")
    ap.add_argument('--blas-threads', type=int, default=1,
                    help='OPENBLAS/OMP/MKL_NUM_THREADS of the nodes (0: leave the environment as it is); '
                         'three nodes on few cores run faster with one each')
    args = ap.parse_args(argv)
    print(machine_line())
    if args.blas_threads > 0:
        for var in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
            os.environ[var] = str(args.blas_threads)

    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ['ROS_DOMAIN_ID'] = str(args.domain_id)
    lib = args.install / 'dynarray_ros' / 'lib' / 'dynarray_ros'
    setup = args.install / 'setup.bash'
    if not (lib / 'simulator').exists() or not setup.exists():
        print(f'soak: no installed executables under {lib} (run colcon build)', file=sys.stderr)
        return 2
    args.logs.mkdir(parents=True, exist_ok=True)

    monitor = Monitor()
    params = {
        'source_localizer': ['-p', 'queue_size:=100000', '-p', 'audio_qos_depth:=1000'],
        'mic_localizer': ['-p', f'max_image_lag:={args.max_image_lag}'],
        # 2 subscribers of each topic: audio has the fusion node and this monitor (with 1 the simulator
        # once started before it had matched the monitor, which then missed the first 12 packets), odom
        # both nodes, image_raw and camera_info the mic_localizer's best-effort and reliable subscriptions
        'simulator': ['-p', f'rate_factor:={args.rate_factor}', '-p', 'wait_for_subscribers:=60.0',
                      '-p', 'min_subscribers:=2'],
    }
    procs = {}
    rss = {}

    def start(name):
        cmd = f'source {setup} && exec {lib / name} --ros-args ' + ' '.join(params[name])
        log = open(args.logs / f'{name}.log', 'w')
        procs[name] = (subprocess.Popen(['bash', '-c', cmd], stdout=log, stderr=subprocess.STDOUT,
                                        start_new_session=True), log)

    ok = True
    try:
        start('source_localizer')
        start('mic_localizer')
        # the simulator starts its clock once it sees subscribers: make sure both consumers are there
        t0 = time.monotonic()
        while time.monotonic() - t0 < 120:
            if monitor.subscribers('audio') >= 2 and monitor.subscribers('image_raw') >= 1:
                break
            time.sleep(0.5)
        else:
            print('soak: the nodes did not subscribe within 120 s', file=sys.stderr)
            return 1
        time.sleep(2.0)
        start('simulator')
        wall_start = time.monotonic()
        time.sleep(5.0)
        rss['start'] = {n: rss_kib(p.pid) for n, (p, _) in procs.items()}
        cpu_start = {n: cpu_seconds(p.pid) for n, (p, _) in procs.items()}
        n_audio_start = monitor.n_audio
        samples = []
        end = wall_start + 60.0 * args.minutes
        while time.monotonic() < end:
            time.sleep(5.0)
            now = time.monotonic()
            samples.append((now - wall_start, {n: rss_kib(p.pid) for n, (p, _) in procs.items()}))
            if 'warm' not in rss and monitor.first_source and now - monitor.first_source >= args.warmup:
                rss['warm'] = samples[-1][1]
            dead = [n for n, (p, _) in procs.items() if p.poll() is not None]
            if dead:
                print(f'soak: {", ".join(dead)} exited early (see {args.logs})', file=sys.stderr)
                ok = False
                break
        sim_vals = monitor.values('simulator')
        rss['end'] = {n: rss_kib(p.pid) for n, (p, _) in procs.items()}
        cpu_end = {n: cpu_seconds(p.pid) for n, (p, _) in procs.items()}
        n_audio_cpu = monitor.n_audio - n_audio_start
        wall_audio = time.monotonic() - wall_start
        # stop the source of audio, then let the fusion node drain its queue
        sim = procs['simulator'][0]
        sim.send_signal(signal.SIGINT)
        try:
            sim.wait(timeout=20)
        except subprocess.TimeoutExpired:
            sim.kill()
        t_drain = time.monotonic()
        while time.monotonic() - t_drain < args.drain_timeout:
            v = monitor.values('source_localizer')
            done = _count(v, 'packets used') + _count(v, 'packets not used')
            if done >= monitor.n_audio and v.get('queue length', '1') == '0':
                break
            time.sleep(1.0)
        time.sleep(2.5)  # one more diagnostics period
        drain_s = time.monotonic() - t_drain
        sl = monitor.values('source_localizer')
        ml = monitor.values('mic_localizer')
        sim_final = monitor.values('simulator') or sim_vals
    finally:
        for name, (p, log) in procs.items():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for name, (p, log) in procs.items():
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
            log.close()
        monitor.close()

    n_mon = monitor.n_audio
    n_sim = _count(sim_final, 'audio packets')
    n_pub = 0
    if monitor.first_stamp is not None:
        n_pub = int(round((monitor.last_stamp - monitor.first_stamp) * 1e-9 / monitor.packet_s)) + 1
    stream_counts = dict(monitor.stream.counts) if monitor.stream else {}
    n_recv = _count(sl, 'audio packets received')
    n_used = _count(sl, 'packets used')
    n_not = _count(sl, 'packets not used')
    dropped = _count(sl, 'queue drops')
    bad = _count(sl, 'bad audio packets')
    errors = _count(sl, 'processing errors')
    lat = monitor.latencies
    sim_time = float(sim_final.get('simulated time (s)', 'nan'))
    figures = {
        'wall_s_audio': round(wall_audio, 1), 'drain_s': round(drain_s, 1),
        'simulated_s': sim_time, 'achieved_rate_factor': sim_final.get('achieved rate factor'),
        'audio_published_from_stamps': n_pub, 'audio_counted_by_simulator_last_diagnostics': n_sim,
        'audio_received_monitor': n_mon, 'monitor_stream_health': stream_counts,
        'audio_received_source_localizer': n_recv, 'processed_used': n_used, 'processed_not_used': n_not,
        'queue_drops': dropped, 'bad_audio_packets': bad, 'processing_errors': errors,
        'sources': len(lat), 'unmatched_sources': monitor.unmatched_sources,
        'latency_median_s': statistics.median(lat) if lat else None,
        'latency_p99_s': percentile(lat, 0.99) if lat else None,
        'latency_max_s': max(lat) if lat else None,
        'node_latency_values': {k: v for k, v in sl.items() if 'latency' in k},
        'not_used_reasons': {k: v for k, v in sl.items() if k.startswith('not used:')},
        'mic_localizer': {k: v for k, v in ml.items() if 'images' in k or 'latency' in k},
        'cpu_ms_per_packet': {n: round((cpu_end[n] - cpu_start[n]) * 1e3 / max(n_audio_cpu, 1), 2)
                              for n in NODES if cpu_end.get(n) is not None and cpu_start.get(n) is not None},
        'blas_threads': args.blas_threads or 'environment',
        'rss_kib': rss,
        'rss_samples_kib': samples,
    }
    print(json.dumps(figures, indent=2, default=str))
    counts_equal = (n_pub == n_mon == n_recv == n_used + n_not and dropped == 0 and bad == 0 and errors == 0
                    and n_sim <= n_pub)
    print(f'packets: published {n_pub} (simulator counter {n_sim} at its last diagnostics), monitor {n_mon}, '
          f'source_localizer received {n_recv}, processed '
          f'{n_used + n_not} (used {n_used}, not used {n_not}), queue drops {dropped}: '
          f'{"EQUAL" if counts_equal else "NOT EQUAL"}')
    if lat:
        print(f'audio -> source latency over {len(lat)} sources: median '
              f'{statistics.median(lat) * 1e3:.1f} ms, p99 {percentile(lat, 0.99) * 1e3:.1f} ms, '
              f'max {max(lat) * 1e3:.1f} ms')
    ref = rss.get('warm') or rss.get('start')
    growth_ok = True
    for name in NODES:
        a, b = (ref or {}).get(name), rss.get('end', {}).get(name)
        if a and b:
            g = b / a - 1.0
            growth_ok &= g <= 0.10
            print(f'RSS {name}: start {rss["start"].get(name, 0) / 1024:.1f} MiB, '
                  f'{"after warm-up" if "warm" in rss else "start"} {a / 1024:.1f} MiB, '
                  f'end {b / 1024:.1f} MiB ({g:+.1%})')
    for name in NODES:
        pts = [(t, r[name]) for t, r in samples if r.get(name) and (not monitor.first_source or t >= 30.0)]
        if len(pts) >= 3:
            n = len(pts)
            mt = sum(t for t, _ in pts) / n
            mr = sum(r for _, r in pts) / n
            slope = (sum((t - mt) * (r - mr) for t, r in pts) / max(sum((t - mt) ** 2 for t, _ in pts), 1e-9))
            print(f'RSS trend {name} (least squares over {n} samples after 30 s): '
                  f'{slope * 60 / 1024:+.2f} MiB/min')
    cpu = figures['cpu_ms_per_packet']
    print(f'CPU per packet over {n_audio_cpu} packets (5 s after start to the end): '
          + ', '.join(f'{n} {v:.1f} ms' for n, v in cpu.items())
          + f' = {sum(cpu.values()):.1f} ms per {monitor.packet_s / args.rate_factor * 1e3:.1f} ms of wall '
          f'at {args.rate_factor:g}x' if monitor.packet_s else '')
    print(f'simulated {sim_time:.1f} s in {wall_audio:.1f} s wall (achieved rate factor '
          f'{sim_final.get("achieved rate factor")}); drain after stop {drain_s:.1f} s')
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2, default=str))
    return 0 if (ok and counts_equal and growth_ok) else 1


if __name__ == '__main__':
    sys.exit(main())
