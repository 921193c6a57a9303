# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Latency through the installed nodes at 1x real time with a 30 fps camera: audio packet -> ``source``.

Starts ``mic_localizer`` and ``source_localizer`` from ``<install>/dynarray_ros/lib/dynarray_ros`` as
separate processes (default parameters, ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, the caller's
``ROS_DOMAIN_ID``) and plays the paper's case (`paper_case`) to them at ``--rate`` (1) x real time:
camera images + camera_info at ``--fps`` (30), odometry at 30 Hz, audio packets of 2048 samples at
11025 Hz (186 ms) each published once complete, as a capture node would. The mic_localizer locates the
wireless microphones from the images; the fusion node waits for the images up to each packet's stamp.

What is measured, per packet used after the warm-up (``--warmup`` s after the first ``source``): the wall
time from the packet's publication (the instant its last sample exists) to the arrival at this process of
the first ``source`` whose stamp is the packet's or later, i.e. the first published estimate that
includes the packet's evidence. Both instants are taken by one clock in this process. With extraction by
time (``extraction.period``) a packet processed less than a period after the previous extraction waits
for the next (trailing) one, so this is the latency of the *evidence* of a packet, which is what a new
source's first estimate waits for; the latency of the publication after a packet that triggers an
extraction is the same figure without that wait. The latency from the packet's stamp (its first sample)
is this plus the packet's duration. Printed: p50, p90, p99, max, the machine line; exit status 0 when
p99 <= 100 ms and the median <= 40 ms.

The images are published from a DDS participant of their own (an rclpy context), as a camera driver's
process would, apart from the odometry and the audio. ``--one-participant`` publishes everything from
one: over Fast DDS's default transports (shared memory between processes on one host) its odometry
then stalls now and then behind the 307 KB images, and both nodes wait ``odom_wait`` (1 s) for it;
measured not to happen with shared memory off, with the LARGE_DATA transports or with the images from a
participant of their own (`docs/performance.md`; which Fast DDS mechanism stalls it was not traced).

Usage: ``python bench/latency.py [--seconds 60] [--fps 30] [--rate 1] [--warmup 5]
[-p extraction.period:=0.0] [-m max_image_lag:=0.15] [--env OPENCV_FOR_THREADS_NUM=2]
[--one-participant]`` (``-p`` goes to
source_localizer, ``-m`` to mic_localizer, ``--env`` into both nodes' environment).
"""

import argparse
import os
from pathlib import Path
import subprocess
import sys
import time

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fusion_rate import cpu_s, Diagnostics  # noqa: E402
from machine_line import machine_line  # noqa: E402
from paper_case import CaseFeed, packet_latencies, render_case, REPO, stop_nodes  # noqa: E402

#: the issue's targets, s
P99_TARGET_S = 0.100
MEDIAN_TARGET_S = 0.040
#: images rendered (cycled: the robot stands still, the sensor noise differs)
IMAGES = 8
#: packets rendered (cycled)
PACKETS = 40


def start(install, name, params, env=()):
    """Start installed node ``name`` with ``params`` (['k:=v', ...]) and ``env`` (['NAME=value'])."""
    exe = Path(install) / 'dynarray_ros' / 'lib' / 'dynarray_ros' / name
    argv = [str(exe), '--ros-args', '-p', 'diagnostics_period:=0.5']
    for p in params:
        argv += ['-p', p]
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1',
               **dict(e.split('=', 1) for e in env))
    return subprocess.Popen(argv, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def report(args, feed, lat, unmatched, diag, cpu):
    """Print the distribution and the figures; return the exit status."""
    q = {p: 1e3 * float(np.percentile(lat, p)) for p in (50, 90, 99)} if lat.size else {}
    period = feed.case.period
    print(f'played {args.seconds:g} s at {args.rate:g}x real time, camera {args.fps:g} fps, '
          f'{feed.n_audio} packets; source_localizer parameters: {" ".join(args.param) or "defaults"}, '
          f'mic_localizer parameters: {" ".join(args.mic_param) or "defaults"}; environment: '
          f'{" ".join(args.env) or "as given"}; images from '
          f'{"the odometry and audio participant" if args.one_participant else "a participant of their own"}'
          f'; FASTDDS_BUILTIN_TRANSPORTS={os.environ.get("FASTDDS_BUILTIN_TRANSPORTS", "unset (default)")}')
    if lat.size:
        print(f'  packet published (its last sample) -> first source including it, {lat.size} packets: '
              f'p50 {q[50]:.1f} ms, p90 {q[90]:.1f} ms, p99 {q[99]:.1f} ms, max {1e3 * lat.max():.1f} ms'
              f' ({unmatched} without a source)')
        print(f'  from the packet stamp (first sample): add {1e3 * period:.0f} ms: '
              f'p50 {q[50] + 1e3 * period:.0f} ms, p99 {q[99] + 1e3 * period:.0f} ms')
    ms = {k: 1e3 * diag.num(f'{k} latency median (s)', float('nan'))
          for k in ('queue wait', 'processing', 'extraction', 'packet to source (wall)')}
    print('  fusion node medians: ' + ', '.join(f'{k} {v:.1f} ms' for k, v in ms.items())
          + f'; extractions {int(diag.num("extractions"))}, packets used {int(diag.num("packets used"))}')
    mic = diag.others['mic_localizer']
    times = {f'{k} {q}': 1e3 * float(mic.get(f'{k} latency {q} (s)', 'nan'))
             for k in ('processing', 'image to microphones (wall)') for q in ('median', 'p99')}
    print('  mic_localizer: ' + ', '.join(f'{k} {v:.1f} ms' for k, v in times.items())
          + f'; images {mic.get("images", 0)}, skipped as stale {mic.get("images skipped (stale)", 0)}')
    print('  CPU s per played s: ' + ', '.join(f'{k} {v / args.seconds:.2f}' for k, v in cpu.items()))
    if args.diagnostics:
        for name, values in (('source_localizer', diag.values),
                             ('mic_localizer', diag.others['mic_localizer'])):
            print(f'  {name} diagnostics: ' + '; '.join(f'{k} {v}' for k, v in sorted(values.items())))
    print('  ' + machine_line())
    ok = lat.size > 0 and q[99] <= 1e3 * P99_TARGET_S and q[50] <= 1e3 * MEDIAN_TARGET_S
    print(f'  targets (p99 <= {1e3 * P99_TARGET_S:.0f} ms, median <= {1e3 * MEDIAN_TARGET_S:.0f} ms): '
          f'{"met" if ok else "NOT met"}')
    return 0 if ok else 1


def main(argv=None):
    """Run the bench (module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[1])
    ap.add_argument('--seconds', type=float, default=60.0, help='simulated seconds played')
    ap.add_argument('--fps', type=float, default=30.0)
    ap.add_argument('--rate', type=float, default=1.0, help='x real time')
    ap.add_argument('--warmup', type=float, default=5.0, help='s after the first source not counted')
    ap.add_argument('--install', type=Path, default=REPO / 'install')
    ap.add_argument('--diagnostics', action='store_true', help="print the fusion node's last diagnostics")
    ap.add_argument('-p', dest='param', action='append', default=[], help='source_localizer name:=value')
    ap.add_argument('--env', action='append', default=[],
                    help="NAME=value in both nodes' environment (e.g. OPENCV_FOR_THREADS_NUM=2)")
    ap.add_argument('-m', dest='mic_param', action='append', default=[], help='mic_localizer name:=value')
    ap.add_argument('--one-participant', action='store_true',
                    help='publish the images from the participant of the odometry and audio')
    args = ap.parse_args(argv)
    import rclpy
    print(machine_line())
    case = render_case(PACKETS, IMAGES)
    procs = {'mic_localizer': start(args.install, 'mic_localizer', args.mic_param, args.env),
             'source_localizer': start(args.install, 'source_localizer', args.param, args.env)}
    rclpy.init()
    node = rclpy.create_node('bench_latency')
    camera_ctx = None if args.one_participant else rclpy.context.Context()
    camera = None
    if camera_ctx is not None:
        rclpy.init(context=camera_ctx)
        camera = rclpy.create_node('bench_latency_camera', context=camera_ctx)
    try:
        feed = CaseFeed(node, case, args.rate, fps=args.fps, camera_node=camera)
        diag = Diagnostics(node, ('mic_localizer',))

        def spin(timeout):
            rclpy.spin_once(node, timeout_sec=timeout)
        deadline = time.monotonic() + 60.0
        while not (feed.connected() and diag.values):
            spin(0.1)
            if time.monotonic() > deadline or any(p.poll() is not None for p in procs.values()):
                print('the nodes did not connect')
                return 1
        cpu0 = {k: cpu_s(p.pid) for k, p in procs.items()}
        feed.play(int(args.seconds / case.period), spin)
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            spin(0.05)
        cpu = {k: cpu_s(p.pid) - cpu0[k] for k, p in procs.items()}
        first = min((t for _, t in feed.sources), default=time.monotonic())
        lat, unmatched = packet_latencies(feed, first + args.warmup)
        return report(args, feed, lat, unmatched, diag, cpu)
    finally:
        node.destroy_node()
        rclpy.shutdown()
        if camera_ctx is not None:
            camera.destroy_node()
            rclpy.shutdown(context=camera_ctx)
        stop_nodes(list(procs.values()))


if __name__ == '__main__':
    sys.exit(main())
