# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
A robot team on reverberant scenes: accuracy alone and as a team, and the bytes on the team topic.

Each scene is ``evaluation.team_trials`` (the paper's section IV.B conditions: RT60 0.3-0.5 s, SNR 10
dB, 6 x 6 x 3 m grid of 0.1 m cells): 3 robots, each with its own 2 microphones at 4 locations in its
own third of the room, sharing evidence increments every 5 packets (0.93 s of audio). Two conditions on
the same recordings: no wireless microphones, and 2 wireless microphones known to robot 1 only. Printed
per scene: each robot's 3D error alone and the team estimate's (robot 1's team grid); then the means,
the increments' serialized size (``rclpy.serialization.serialize_message`` of the
``ros.codecs.team_evidence`` message) as bytes and Mbit/s per robot, and the same run with 16-bit
peak-scaled increments (the quantization's accuracy cost); the size of each robot's own snapshot at the
end and its bandwidth at the node's default snapshot period.

Usage::

    python bench/team.py                  # 10 scenes (about 6 minutes on 2 loaded cores)
    python bench/team.py --scenes 3 --first 100
"""

import argparse
from pathlib import Path
import sys
import time

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dynarray_ros.evaluation import team_trials  # noqa: E402
from dynarray_ros.ros.team_link import TEAM_PARAMETERS  # noqa: E402

SNAPSHOT_PERIOD_S = {p.name: p.default for p in TEAM_PARAMETERS}['team_snapshot_period']


def serialized_bytes(message):
    """Bytes of ``message`` (a team_packet.TeamMessage) as DDS carries it (CDR of UInt8MultiArray)."""
    from rclpy.serialization import serialize_message

    from dynarray_ros.ros.codecs.team_evidence import team_message
    return len(serialize_message(team_message(message)))


def main(argv=None):
    """Run the bench (module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument('--scenes', type=int, default=10)
    ap.add_argument('--first', type=int, default=0)
    args = ap.parse_args(argv)
    rows = {(w, b): [] for w in (False, True) for b in (8, 16)}
    sizes = {False: [], True: []}
    snapshots = {False: [], True: []}
    t0 = time.perf_counter()
    for seed in range(args.first, args.first + args.scenes):
        per_robot, recordings = team_trials.record_team(seed)
        for wireless in (False, True):
            for bits in (8, 16):
                # 8 bits at the default step, or the 16-bit peak-scaled reference (error ~1e-5 of the peak)
                step = team_trials.DEFAULT_STEP if bits == 8 else 0.0
                count = serialized_bytes if bits == 8 else None
                out = team_trials.run_team_scene(per_robot, recordings, wireless=wireless, bits=bits,
                                                 step=step, serialized=count)
                rows[wireless, bits].append([r.alone_error for r in out.robots] + [out.team_error])
                if bits == 8:
                    sizes[wireless] += [n for r in out.robots for n in r.increment_bytes]
                    snapshots[wireless] += [r.snapshot_bytes for r in out.robots]
            alone = ' '.join(f'{e:.3f}' for e in rows[wireless, 8][-1][:-1])
            team8, team16 = rows[wireless, 8][-1][-1], rows[wireless, 16][-1][-1]
            print(f'scene {seed:3d} {"wireless  " if wireless else "robot-only"}: alone {alone} m, team '
                  f'{team8:.3f} m (16-bit increments: {team16:.3f} m)', flush=True)
    _summary(rows, sizes, snapshots, time.perf_counter() - t0)
    return 0


def _summary(rows, sizes, snapshots, seconds):
    interval = team_trials.INTERVAL_PACKETS * 2048 / 11025.0
    for wireless in (False, True):
        name = 'robot 1 + 2 wireless' if wireless else 'robot microphones only'
        for bits in (8, 16):
            m = np.mean(rows[wireless, bits], axis=0)
            median = np.median(np.array(rows[wireless, bits])[:, -1])
            print(f'{name}, {bits}-bit increments: mean 3D error alone '
                  + ' / '.join(f'{v:.3f}' for v in m[:-1]) + f' m, team {m[-1]:.3f} m (median {median:.3f})')
        b = np.array(sizes[wireless])
        print(f'{name}: increment {b.mean() / 1e3:.1f} kB mean, {b.max() / 1e3:.1f} kB max serialized, every '
              f'{interval:.2f} s: {b.mean() * 8 / interval / 1e6:.3f} Mbit/s mean, '
              f'{b.max() * 8 / interval / 1e6:.3f} Mbit/s max per robot')
        s = np.array(snapshots[wireless])
        print(f'{name}: own snapshot at the end {s.mean() / 1e3:.1f} kB mean, {s.max() / 1e3:.1f} kB max: '
              f'{s.max() * 8 / SNAPSHOT_PERIOD_S / 1e6:.3f} Mbit/s max at one per {SNAPSHOT_PERIOD_S:g} s')
    print(f'{seconds:.0f} s')


if __name__ == '__main__':
    sys.exit(main())
