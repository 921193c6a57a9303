# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Bad input in the ROS-free core: odometry jumps, audio stamp faults, grids too large, no odometry, fuzz."""

import math
import os
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest

from dynarray_ros.acoustics.source_localization import SourceLocalizer
from dynarray_ros.audio.stream_health import AudioStreamMonitor
from dynarray_ros.core.geometry import PoseBuffer
from dynarray_ros.core.microphone import KnownMicrophone
from dynarray_ros.core.spatial_grid import check_grid_memory, GridSpec, GridTooLargeError

REPO = Path(__file__).resolve().parents[2]
UNIT_Q = [0.0, 0.0, 0.0, 1.0]


def _yaw(angle):
    return [0.0, 0.0, math.sin(angle / 2), math.cos(angle / 2)]


# ---------------------------------------------------------------------------------------- odometry
def test_pose_jump_refused_and_counted_good_poses_around_it_kept():
    buf = PoseBuffer(max_speed=2.0, max_angular_speed=3.0)
    for k in range(11):
        assert buf.add_pose(0.1 * k, [0.05 * k, 0.0, 0.0], UNIT_Q) == 'ok'   # 0.5 m/s
    assert buf.add_pose(1.1, [5.0, 0.0, 0.0], UNIT_Q) == 'jump'             # 45 m/s glitch
    assert buf.n_jumps == 1 and 'odometry jump' in buf.last_rejection and 'm/s' in buf.last_rejection
    assert buf.add_pose(1.2, [0.6, 0.0, 0.0], UNIT_Q) == 'ok'
    # the glitch never entered the buffer: the pose at 1.1 s is interpolated from its neighbours
    np.testing.assert_allclose(buf.at(1.1).translation, [0.55, 0.0, 0.0], atol=1e-12)
    assert buf.add_pose(1.3, [0.65, 0.0, 0.0], _yaw(2.5)) == 'jump'        # 25 rad/s
    assert 'rad' in buf.last_rejection and buf.n_relocalizations == 0


def test_persisting_jump_is_a_relocalization_and_is_not_interpolated_across():
    buf = PoseBuffer(max_speed=2.0, jump_persist=3, tolerance_s=0.02)
    for k in range(11):
        buf.add_pose(0.1 * k, [0.0, 0.0, 0.0], UNIT_Q)
    statuses = [buf.add_pose(1.0 + 0.1 * k, [3.0 + 0.01 * k, 0.0, 0.0], UNIT_Q) for k in range(1, 4)]
    assert statuses == ['jump', 'jump', 'relocalized']
    assert buf.n_relocalizations == 1 and buf.n_jumps == 3
    np.testing.assert_allclose(buf.at(1.3).translation, [3.03, 0.0, 0.0])
    np.testing.assert_allclose(buf.at(1.0).translation, [0.0, 0.0, 0.0])
    # between the last old pose and the first new one there is no pose: nothing is made up
    assert buf.at(1.05) is None
    np.testing.assert_allclose(buf.at(1.095).translation, [3.01, 0.0, 0.0])
    assert buf.add_pose(1.4, [3.04, 0.0, 0.0], UNIT_Q) == 'ok'


def test_inconsistent_glitches_do_not_relocalize():
    buf = PoseBuffer(max_speed=2.0, jump_persist=2)
    buf.add_pose(0.0, [0.0, 0.0, 0.0], UNIT_Q)
    assert buf.add_pose(0.1, [5.0, 0.0, 0.0], UNIT_Q) == 'jump'
    assert buf.add_pose(0.2, [-5.0, 0.0, 0.0], UNIT_Q) == 'jump'   # not consistent with the first glitch
    assert buf.n_relocalizations == 0
    assert buf.add_pose(0.3, [0.1, 0.0, 0.0], UNIT_Q) == 'ok'


@pytest.mark.parametrize('position, quaternion, words', [
    ([0.0, np.nan, 0.0], UNIT_Q, 'finite'),
    ([0.0, 0.0, 0.0], [0.0, 0.0, np.inf, 1.0], 'not finite'),
    ([0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.8], 'not a unit quaternion'),
    ([0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0], 'not a unit quaternion'),
])
def test_bad_odometry_values_raise_with_reason_and_leave_buffer_intact(position, quaternion, words):
    buf = PoseBuffer()
    buf.add_pose(0.0, [1.0, 2.0, 3.0], UNIT_Q)
    with pytest.raises(ValueError, match=words):
        buf.add_pose(0.1, position, quaternion)
    assert len(buf) == 1
    np.testing.assert_allclose(buf.at(0.0).translation, [1.0, 2.0, 3.0])


def test_jump_check_can_be_disabled():
    buf = PoseBuffer(max_speed=None, max_angular_speed=None)
    buf.add_pose(0.0, [0.0, 0.0, 0.0], UNIT_Q)
    assert buf.add_pose(0.01, [100.0, 0.0, 0.0], _yaw(3.0)) == 'ok'


def test_without_odometry_robot_microphones_are_unknown():
    """The fusion node passes only microphones known at the stamp: none from odometry means a skip."""
    grid = GridSpec(np.array([-1.0, -1.0, 0.0]), np.array([1.0, 1.0, 1.0]), 0.25)
    loc = SourceLocalizer(grid, 11025.0)
    frames = np.random.default_rng(0).normal(size=(3, 1024))
    names = ['robot_left', 'robot_right', 'wireless_a']
    buf = PoseBuffer()
    pose = buf.at(5.0)
    assert pose is None
    known = {} if pose is None else {'robot_left': None}
    known['wireless_a'] = KnownMicrophone('wireless_a', 2, np.array([0.5, 0.5, 0.5]), 0.01)
    res = loc.process_packet(frames, names, 5.0, known)
    assert not res.used and 'too few microphones' in res.reason
    assert loc.counters['skipped_too_few_mics'] == 1 and loc.counters['packets_used'] == 0


# ---------------------------------------------------------------------------------------- audio stamps
FS = 11025.0
N = 2048
DUR = N / FS


def _kinds(monitor, stamps):
    return [monitor.check(t, N).kind for t in stamps]


def test_continuous_stream_is_ok_and_rate_measured():
    mon = AudioStreamMonitor(FS, N, rate_window_s=5.0)
    t0 = 1.7e9
    kinds = _kinds(mon, [t0 + k * DUR + 1e-4 * math.sin(k) for k in range(60)])
    assert set(kinds) == {'ok'}
    assert mon.last_measured_rate == pytest.approx(FS, rel=1e-4)


def test_gap_counts_dropped_packets_and_next_packets_are_ok():
    mon = AudioStreamMonitor(FS, N)
    stamps = [k * DUR for k in range(5)] + [k * DUR for k in range(8, 12)]
    events = [mon.check(t, N) for t in stamps]
    assert [e.kind for e in events] == ['ok'] * 5 + ['gap'] + ['ok'] * 3
    assert events[5].dropped == 3 and mon.counts['dropped_packets'] == 3 and events[5].use
    assert 'gap' in events[5].message and '3 packets dropped' in events[5].message


def test_backwards_and_duplicate_refused_then_stream_continues():
    mon = AudioStreamMonitor(FS, N)
    for k in range(4):
        mon.check(k * DUR, N)
    dup = mon.check(3 * DUR, N)
    back = mon.check(1 * DUR, N)
    assert dup.kind == 'duplicate' and not dup.use and 'duplicate' in dup.message
    assert back.kind == 'backwards' and not back.use and 'before' in back.message
    assert mon.check(4 * DUR, N).kind == 'ok'
    assert mon.counts['backwards'] == 1 and mon.counts['duplicate'] == 1


def test_restarted_source_resyncs_after_consistent_packets():
    mon = AudioStreamMonitor(FS, N, resync_after=3)
    for k in range(10):
        mon.check(100.0 + k * DUR, N)
    kinds = _kinds(mon, [50.0 + k * DUR for k in range(5)])
    assert kinds == ['backwards', 'backwards', 'resync', 'ok', 'ok']


def test_wrong_sample_rate_is_reported_with_measured_rate():
    # the device really runs at 11000 Hz while the stamps say 11025 Hz
    true_rate = 11000.0
    mon = AudioStreamMonitor(FS, N, rate_window_s=5.0, rate_tolerance=0.001)
    events = [mon.check(k * N / true_rate, N) for k in range(80)]
    mism = [e for e in events if e.kind == 'rate_mismatch']
    assert mism, [e.kind for e in events]
    assert mism[0].measured_rate == pytest.approx(true_rate, rel=1e-6)
    assert '11000.0 Hz measured' in mism[0].message
    # reported once per window, not on every packet; no packet is refused
    assert len(mism) <= 80 * N / true_rate / 5.0 + 1 and all(e.use for e in events)
    assert 'gap' not in {e.kind for e in events}


def test_non_finite_stamp_refused():
    mon = AudioStreamMonitor(FS, N)
    ev = mon.check(float('nan'), N)
    assert not ev.use and 'nan' in ev.message


# ---------------------------------------------------------------------------------------- memory
def test_grid_too_large_refused_before_allocating_with_the_size():
    big = GridSpec(np.array([-3.0, -3.0, 0.0]), np.array([3.0, 3.0, 3.0]), 0.01)   # 600x600x300
    with pytest.raises(GridTooLargeError) as err:
        check_grid_memory(big, 28, budget_bytes=4 * 10 ** 9)
    msg = str(err.value)
    assert '600x600x300' in msg and '28 microphone pairs' in msg and 'budget 4.0 GB' in msg
    need = big.memory_bytes(28)
    assert f'{need / 1e9:.1f} GB' in msg
    # lookups alone: 108e6 cells * 28 pairs * 2 bytes
    assert need > big.n_cells * 28 * 2
    small = GridSpec(np.array([-3.0, -3.0, 0.0]), np.array([3.0, 3.0, 3.0]), 0.1)
    assert check_grid_memory(small, 28) == small.memory_bytes(28)


def test_source_localizer_refuses_a_grid_too_large():
    big = GridSpec(np.array([-3.0, -3.0, 0.0]), np.array([3.0, 3.0, 3.0]), 0.01)
    with pytest.raises(GridTooLargeError, match='needs'):
        SourceLocalizer(big, 11025.0, expected_pairs=28, memory_budget_bytes=10 ** 9)
    # default budget: half of MemAvailable; a 0.5 mm grid (5e10 cells) never fits on a robot computer
    huge = GridSpec(np.array([-3.0, -3.0, 0.0]), np.array([3.0, 3.0, 3.0]), 0.0005)
    with pytest.raises(GridTooLargeError):
        SourceLocalizer(huge, 11025.0)


def test_from_config_uses_every_pair_of_the_array():
    class Cfg:
        speed_of_sound = 343.0
        sample_rate = 11025.0
        grid = GridSpec(np.array([-3.0, -3.0, 0.0]), np.array([3.0, 3.0, 3.0]), 0.1)
        microphones = list(range(8))

    loc = SourceLocalizer.from_config(Cfg)
    assert loc.memory_bytes == Cfg.grid.memory_bytes(28)
    with pytest.raises(GridTooLargeError, match='28 microphone pairs'):
        SourceLocalizer.from_config(Cfg, memory_budget_bytes=loc.memory_bytes - 1)


# ---------------------------------------------------------------------------------------- fuzz (CI run)
@pytest.mark.slow
def test_fuzz_conversions_short_run():
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    # a fixed seed: CI replays what passed here; the unseeded bench run is the one that hunts
    out = subprocess.run([sys.executable, str(REPO / 'bench' / 'fuzz_conversions.py'),
                          '--seconds', '20', '--seed', '2026'],
                         capture_output=True, text=True, timeout=120, env=env, cwd=REPO)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    assert 'undocumented exceptions: 0' in out.stdout


def test_a_far_future_packet_is_refused_without_adding_packets_missed():
    mon = AudioStreamMonitor(FS, N, resync_after=3, jump_s=5.0)
    for k in range(10):
        mon.check(100.0 + k * DUR, N)
    ev = mon.check(1e9, N)
    assert ev.kind == 'ahead' and not ev.use and 'clock jump' in ev.message
    assert _kinds(mon, [100.0 + k * DUR for k in range(10, 13)]) == ['ok'] * 3
    assert mon.counts['dropped_packets'] == 0 and mon.counts['gap'] == 0


def test_a_long_outage_re_anchors_after_consistent_packets_and_counts_no_missed_packets():
    mon = AudioStreamMonitor(FS, N, resync_after=3, jump_s=5.0)
    for k in range(10):
        mon.check(100.0 + k * DUR, N)
    kinds = _kinds(mon, [5000.0 + k * DUR for k in range(5)])
    assert kinds == ['ahead', 'ahead', 'resync', 'ok', 'ok'] and mon.counts['dropped_packets'] == 0
    # a short gap is still a gap with its missed packets
    events = [mon.check(5000.0 + k * DUR, N) for k in range(8, 10)]
    assert events[0].kind == 'gap' and events[0].dropped == 3
