# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The installed fusion node offered the paper's case at N x real time over DDS: packets processed, source rate.

Starts ``<install>/dynarray_ros/lib/dynarray_ros/source_localizer`` as its own process (default
parameters unless ``-p name:=value`` are given) with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and the
caller's ``ROS_DOMAIN_ID``; plays the paper's case (`paper_case`: 4 microphones, 108 000 cells) at
``--rate`` x real time (20: 107.7 packets/s) with its odometry (30 Hz simulated) and a
``microphone_table`` of the wireless microphones (3 Hz simulated), then prints:

- packets offered, and processed (``packets used`` + ``packets not used`` of the node's /diagnostics) at
  the end of the offering and after a drain of ``--drain`` s, dropped from its queue;
- ``source`` messages received while the packets were offered, their rate (count over the time from the
  first to the last packet published) and the longest gap between two;
- the node's median processing, extraction and queue-wait times, extractions, and its CPU per packet
  (user + system of the process, all threads: decoding, DDS, core, extraction), and that of its four
  busiest threads (``main``: the executor, every message's callback; the worker, a Python thread under
  the process's name; DDS's own);
- the machine line (`machine_line`).

Exit status 0 when >= 95 % of the offered packets were processed by the end of the offering (the node
kept pace; what a drain adds came from the queue's backlog, which a longer offering overflows) and
``source`` came at >= 5 Hz; 1 otherwise. Usage: ``python bench/fusion_rate.py [--rate 20] [--packets 1000]
[--unique 40] [--drain 3] [--odom-hz 30] [-p extraction.period:=0.0]``.
"""

import argparse
import os
from pathlib import Path
import subprocess
import sys
import time

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine_line import machine_line  # noqa: E402
from paper_case import CaseFeed, packet_latencies, render_case, REPO, stop_nodes  # noqa: E402

#: the issue's targets: share of the offered packets processed, and the source rate, Hz
MIN_PROCESSED = 0.95
MIN_SOURCE_HZ = 5.0


def cpu_s(pid):
    """User + system CPU seconds of process ``pid`` so far."""
    return _stat_cpu(Path(f'/proc/{pid}/stat'))


def thread_cpu_s(pid):
    """
    User + system CPU seconds of each thread of ``pid`` so far: {label: s}.

    The label is ``main`` for the main thread (the executor: callbacks, message decoding), else the
    thread's kernel name and id (Python threads keep the process's name; DDS threads have their own).
    """
    out = {}
    for task in Path(f'/proc/{pid}/task').iterdir():
        try:
            name = 'main' if task.name == str(pid) else f'{(task / "comm").read_text().strip()}#{task.name}'
            out[name] = _stat_cpu(task / 'stat')
        except OSError:   # the thread ended meanwhile
            continue
    return out


def _stat_cpu(stat):
    fields = stat.read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


class Diagnostics:
    """The latest /diagnostics values of the fusion node (and of ``others``: node name -> values)."""

    def __init__(self, node, others=()):
        from diagnostic_msgs.msg import DiagnosticArray
        self.values = {}
        self.others = {name: {} for name in others}
        node.create_subscription(DiagnosticArray, '/diagnostics', self._on, 100)

    def _on(self, msg):
        from dynarray_ros.ros.codecs.diagnostics import diagnostic_values
        for s in msg.status:
            if s.name.endswith('source_localizer'):
                self.values = diagnostic_values(s)
            for name in self.others:
                if s.name.endswith(name):
                    self.others[name] = diagnostic_values(s)

    def num(self, key, default=0.0):
        """Return the value of ``key`` as a float (``default`` when missing)."""
        try:
            return float(self.values.get(key, default))
        except ValueError:
            return default

    def processed(self):
        """Return the number of packets processed by the node, used or not."""
        return int(self.num('packets used') + self.num('packets not used'))


def start_node(install, params):
    """Start the installed source_localizer with ``params`` (['name:=value', ...]); the process."""
    exe = Path(install) / 'dynarray_ros' / 'lib' / 'dynarray_ros' / 'source_localizer'
    argv = [str(exe), '--ros-args', '-p', 'diagnostics_period:=0.25']
    for p in params:
        argv += ['-p', p]
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1')
    return subprocess.Popen(argv, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def report(args, feed, diag, wall, processed_end, cpu, threads):
    """Print the figures (``threads``: CPU s of the node's threads by name); return the exit status."""
    n = feed.n_audio
    sent = [t for t in feed.published.values()]
    t_first, t_last = min(sent), max(sent)
    during = sorted(t for _, t in feed.sources if t <= t_last)
    rate = len(during) / (t_last - t_first) if t_last > t_first else 0.0
    gaps = [b - a for a, b in zip(during, during[1:])]
    processed = diag.processed()
    ms = {k: 1e3 * diag.num(f'{k} latency median (s)', float('nan'))
          for k in ('processing', 'extraction', 'queue wait', 'packet to source (wall)')}
    print(f'offered {n} packets at {args.rate:g}x real time ({n / wall:.1f} packets/s over {wall:.1f} s) '
          f'with odometry ({args.odom_hz:g} Hz simulated) and microphone_table; '
          f'node parameters: {" ".join(args.param) or "defaults"}')
    print(f'  processed {processed_end} by the end of the offering ({100.0 * processed_end / n:.1f} %), '
          f'{processed} after {args.drain:g} s more ({100.0 * processed / n:.1f} %); '
          f'dropped {int(diag.num("queue drops"))}, used {int(diag.num("packets used"))}')
    print(f'  source: {len(during)} messages while offered = {rate:.2f} Hz, longest gap '
          f'{1e3 * max(gaps, default=float("nan")):.0f} ms; extractions {int(diag.num("extractions"))}')
    print('  node medians: ' + ', '.join(f'{k} {v:.1f} ms' for k, v in ms.items()))
    lat, unmatched = packet_latencies(feed, t_first + args.warmup)
    if lat.size:
        q = np.percentile(lat, [50, 90, 99]) * 1e3
        print(f'  packet published -> first source including it ({lat.size} packets after {args.warmup:g} s, '
              f'{unmatched} without): p50 {q[0]:.1f}, p90 {q[1]:.1f}, p99 {q[2]:.1f}, '
              f'max {1e3 * lat.max():.1f} ms')
    per = 1e3 * cpu / max(processed, 1)
    print(f'  node CPU {cpu:.1f} s = {per:.1f} ms per processed packet (all threads)')
    busiest = sorted(threads.items(), key=lambda kv: -kv[1])[:4]
    print('  by thread, ms per processed packet: '
          + ', '.join(f'{name} {1e3 * s / max(processed, 1):.1f}' for name, s in busiest))
    print('  ' + machine_line())
    ok = processed_end >= MIN_PROCESSED * n and rate >= MIN_SOURCE_HZ
    print(f'  targets (>= {100 * MIN_PROCESSED:.0f} % processed by the end of the offering, '
          f'source >= {MIN_SOURCE_HZ:g} Hz): {"met" if ok else "NOT met"}')
    return 0 if ok else 1


def main(argv=None):
    """Run the bench (module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[1])
    ap.add_argument('--rate', type=float, default=20.0, help='x real time')
    ap.add_argument('--packets', type=int, default=1000, help='packets offered')
    ap.add_argument('--unique', type=int, default=40, help='packets rendered (cycled)')
    ap.add_argument('--drain', type=float, default=3.0, help='s after the offering before the count')
    ap.add_argument('--warmup', type=float, default=2.0, help='s of the offering left out of the latencies')
    ap.add_argument('--odom-hz', type=float, default=30.0, help='odometry rate, simulated Hz')
    ap.add_argument('--install', type=Path, default=REPO / 'install')
    ap.add_argument('-p', dest='param', action='append', default=[], help='node parameter name:=value')
    args = ap.parse_args(argv)
    import rclpy
    print(machine_line())
    case = render_case(args.unique)
    proc = start_node(args.install, args.param)
    rclpy.init()
    node = rclpy.create_node('bench_fusion_rate')
    try:
        feed, diag = CaseFeed(node, case, args.rate, odom_hz=args.odom_hz), Diagnostics(node)

        def spin(timeout):
            rclpy.spin_once(node, timeout_sec=timeout)
        deadline = time.monotonic() + 60.0
        while not (feed.connected() and diag.values):
            spin(0.1)
            if time.monotonic() > deadline or proc.poll() is not None:
                print('source_localizer did not connect')
                return 1
        cpu0, threads0 = cpu_s(proc.pid), thread_cpu_s(proc.pid)
        wall = feed.play(args.packets, spin)
        end = time.monotonic() + 0.3  # one diagnostics period: the count as of the end of the offering
        while time.monotonic() < end:
            spin(0.05)
        processed_end = diag.processed()
        end = time.monotonic() + args.drain
        while time.monotonic() < end:
            spin(0.05)
        threads = {k: v - threads0.get(k, 0.0) for k, v in thread_cpu_s(proc.pid).items()}
        return report(args, feed, diag, wall, processed_end, cpu_s(proc.pid) - cpu0, threads)
    finally:
        node.destroy_node()
        rclpy.shutdown()
        stop_nodes([proc])


if __name__ == '__main__':
    sys.exit(main())
