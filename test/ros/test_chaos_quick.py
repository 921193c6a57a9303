# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The chaos soak's quick form: ``bench/chaos.py`` for 30 s of wall per run, every kind of fault injected.

The installed simulator, mic_localizer and source_localizer run at 2x real time twice (clean, then chaos,
same scenario seed and simulated length). Asserted: no node exits early and all exit 0 when stopped, every
kind of fault was injected and each injection was followed by a good ``source`` within the recovery bound
docs/reliability.md states, the final error equals the clean run's within a tolerance, and each node's
resident memory stayed within the clean peak plus its allowance.
"""

import os
import random
from pathlib import Path
import sys

import pytest

pytest.importorskip('rclpy')

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / 'bench'))
import chaos  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]

#: wall s from an injection to a good ``source``: the bound docs/reliability.md states
RECOVERY_BOUND_S = 15.0
#: m: chaos vs clean final error (both ~0.03 m; the refused faults change nothing the fusion keeps)
ERROR_TOLERANCE_M = 0.15
#: fraction of the clean run's ``source`` messages the chaos run must still give (a stamp loop costs the
#: packets until the stream re-anchors back; the rest of the faults cost none)
MIN_SOURCE_FRACTION = 0.7


def test_every_fault_is_survived_within_the_bound(tmp_path):
    if not (ROOT / 'install' / 'dynarray_ros' / 'lib' / 'dynarray_ros' / 'simulator').exists():
        pytest.skip('the nodes are not installed (colcon build)')
    args = chaos.parse_args(['--minutes', '0.5', '--rounds', '2', '--gap', '0.2', '0.4', '--settle', '5',
                             '--quiet', '6', '--domain-id', os.environ['ROS_DOMAIN_ID'],
                             '--install', str(ROOT / 'install'), '--bound', str(RECOVERY_BOUND_S),
                             '--error-tolerance', str(ERROR_TOLERANCE_M)])
    clean = chaos.run_once(args, chaos=False, logs=tmp_path / 'clean')
    hit = chaos.run_once(args, chaos=True, logs=tmp_path / 'chaos')
    passed = chaos.report(clean, hit, args)
    logs = {n: (tmp_path / 'chaos' / f'{n}.log').read_text()[-2000:] for n in chaos.NODES}
    assert not clean['crashed_early'] and not hit['crashed_early'], (hit['crashed_early'], logs)
    assert set(hit['exit_codes'].values()) == {0} == set(clean['exit_codes'].values()), logs
    assert {k for _, _, k in hit['injections']} == set(chaos.KINDS)
    late = [(k, r) for (_, _, k), r in zip(hit['injections'], hit['recovery_s'])
            if r is None or r > RECOVERY_BOUND_S]
    assert not late, (late, logs)
    assert abs(hit['final_error_m'] - clean['final_error_m']) <= ERROR_TOLERANCE_M
    assert hit['sources'] >= MIN_SOURCE_FRACTION * clean['sources'], (hit['sources'], clean['sources'])
    for n in chaos.NODES:
        peak_clean = max(v for v in clean['rss_kib'][n] if v) / 1024.0
        peak = max(v for v in hit['rss_kib'][n] if v) / 1024.0
        assert peak <= peak_clean + chaos.RSS_ALLOWANCE_MIB[n], (n, peak_clean, peak)
    assert passed


def test_recovery_is_the_first_good_source_of_a_newer_packet_and_none_without_one():
    truth = (1.0, 0.0, 1.0)
    sources = [(10.5, 100, truth),                 # received after the injection, but an older packet
               (11.0, 300, (5.0, 5.0, 1.0)),       # newer, but far from the truth
               (12.0, 400, (1.1, 0.0, 1.0))]       # the recovery
    injections = [(10.0, 200, 'audio future stamp'), (13.0, 400, 'odom stamp loop')]
    assert chaos.recovery_times(injections, sources, 0.75, truth) == [2.0, None]
    assert chaos.final_error(sources, truth, 0.2) == pytest.approx(0.1)
    order = chaos.schedule(['a', 'b', 'c'], 2, random.Random(1))
    assert sorted(order[:3]) == sorted(order[3:]) == ['a', 'b', 'c']
