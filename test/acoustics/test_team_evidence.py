# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Team evidence: increments with error feedback, a ledger applying each once, snapshots, relays."""

import numpy as np
import pytest

from dynarray_ros.acoustics.team_evidence import ContributionBuilder, TeamLedger
from dynarray_ros.acoustics.team_packet import decode, encode, GridSignature, SNAPSHOT, TeamMessage
from dynarray_ros.core.spatial_grid import GridSpec

GRID = GridSpec(np.array([-1.0, -1.0, 0.0]), np.array([1.0, 1.0, 1.0]), 0.1)
SIG = GridSignature.of(GRID, 'map')


def _robot_run(robot_id, n_increments, seed):
    """A builder fed a growing own grid: its increments (decoded messages) and its final own grid."""
    rng = np.random.default_rng(seed)
    builder = ContributionBuilder(robot_id, SIG)
    own = np.zeros(SIG.n_cells)
    out = []
    for i in range(n_increments):
        own += rng.normal(0, 3, SIG.n_cells)          # a few packets' log-odds
        out.append(decode(encode(builder.increment(own, i, i + 1))))
    return builder, own, out


def _ledger(robot_id='me'):
    return TeamLedger(SIG, (robot_id, 1))


def test_published_sum_tracks_the_own_grid_within_half_a_step():
    """Error feedback: quantization errors do not pile up over many increments."""
    builder, own, msgs = _robot_run('a', 50, 0)
    step = msgs[-1].entries[0].scale
    assert step >= builder.step
    assert np.abs(builder.published - own).max() <= step / 2 * 1.001
    total = sum(m.entries[0].values.astype(np.float64) for m in msgs)
    np.testing.assert_allclose(total, builder.published, atol=1e-4)


def test_any_order_and_duplicates_give_the_same_team_sum():
    _, own_a, a = _robot_run('a', 12, 1)
    _, own_b, b = _robot_run('b', 9, 2)
    in_order = _ledger()
    for m in a + b:
        in_order.receive(m, 0.0)
    shuffled = _ledger()
    stream = a + b + a[3:7] + b[:2]
    order = np.random.default_rng(3).permutation(len(stream))
    for i in order:
        shuffled.receive(stream[i], 0.0)
    np.testing.assert_allclose(shuffled.team_sum, in_order.team_sum, atol=1e-9)
    assert shuffled.counters['duplicates'] == 6
    assert shuffled.counters['out of order'] > 0
    assert shuffled.counters['increments applied'] == 21
    # the team sum is each robot's own grid within quantization
    np.testing.assert_allclose(in_order.team_sum, own_a + own_b, atol=0.5)


def test_own_echo_and_another_grid_are_not_applied():
    builder, _, msgs = _robot_run('me', 3, 4)
    ledger = TeamLedger(SIG, ('me', builder.session))
    for m in msgs:
        ledger.receive(m, 0.0)
    assert not ledger.team_sum.any() and ledger.counters['own echoes'] == 3
    other = TeamLedger(GridSignature.of(GRID, 'odom'), ('x', 1))
    notes = other.receive(msgs[0], 0.0)
    assert other.counters['refused grid'] == 1 and 'frame' in notes[0] and not other.team_sum.any()


def test_a_restarted_robot_is_a_new_session_and_its_old_evidence_stays():
    _, own_1, first = _robot_run('a', 4, 5)
    _, own_2, second = _robot_run('a', 4, 6)     # same robot id, new random session, seqs from 0 again
    ledger = _ledger()
    for m in first + second:
        ledger.receive(m, 0.0)
    assert len(ledger.sessions) == 2 and ledger.counters['duplicates'] == 0
    np.testing.assert_allclose(ledger.team_sum, own_1 + own_2, atol=0.5)   # two half steps


def test_a_late_joiner_gets_everything_once_from_a_snapshot():
    builder, own, msgs = _robot_run('a', 10, 7)
    snap = decode(encode(TeamMessage(SNAPSHOT, SIG, [builder.own_entry(10.0)])))
    late = _ledger()
    late.receive(msgs[9], 0.0)              # one increment arrives before the snapshot
    late.receive(snap, 0.0)
    for m in msgs:                          # then the increments again (e.g. a replay): all known
        late.receive(m, 0.0)
    assert late.counters['snapshots applied'] == 1
    assert late.counters['increments applied'] == 1
    assert late.counters['duplicates'] == 10
    np.testing.assert_allclose(late.team_sum, own, atol=0.5)   # 2 half steps
    late.receive(snap, 0.0)
    assert late.counters['snapshots redundant'] == 1


def test_a_snapshot_keeps_the_increments_after_it():
    builder = ContributionBuilder('a', SIG)
    rng = np.random.default_rng(8)
    own = np.zeros(SIG.n_cells)
    msgs = []
    for i in range(6):
        own += rng.normal(0, 2, SIG.n_cells)
        msgs.append(decode(encode(builder.increment(own, i, i + 1))))
        if i == 2:
            snap = decode(encode(TeamMessage(SNAPSHOT, SIG, [builder.own_entry(3.0)])))
    ledger = _ledger()
    for m in msgs[3:]:                 # increments 3..5 first, increments 0..2 lost
        ledger.receive(m, 0.0)
    ledger.receive(snap, 0.0)          # snapshot through seq 2 fills the gap
    np.testing.assert_allclose(ledger.team_sum, own, atol=0.5)   # 2 half steps
    ledger.receive(msgs[1], 0.0)
    assert ledger.counters['duplicates'] == 1


def test_folded_increments_bound_memory_and_refuse_an_older_snapshot():
    builder = ContributionBuilder('a', SIG)
    rng = np.random.default_rng(9)
    own = np.zeros(SIG.n_cells)
    ledger = TeamLedger(SIG, ('me', 1), max_recent=4)
    for i in range(10):
        own += rng.normal(0, 2, SIG.n_cells)
        m = decode(encode(builder.increment(own, i, i + 1)))
        if i == 1:
            early = decode(encode(TeamMessage(SNAPSHOT, SIG, [builder.own_entry(2.0)])))
        if i != 0:                    # seq 0 lost
            ledger.receive(m, 0.0)
    assert len(ledger.sessions[('a', builder.session)].recent) == 4
    assert ledger.counters['folded'] == 5
    notes = ledger.receive(early, 0.0)
    assert ledger.counters['snapshots older than folded'] == 1 and 'folded' in notes[0]
    late = decode(encode(TeamMessage(SNAPSHOT, SIG, [builder.own_entry(10.0)])))
    ledger.receive(late, 0.0)          # through seq 9: the lost seq 0 is back
    np.testing.assert_allclose(ledger.team_sum, own, atol=0.5)   # 2 half steps


def test_silent_sessions_are_relayed_and_applied_once():
    _, own_a, a = _robot_run('a', 5, 10)
    relay = _ledger('r')
    for m in a:
        relay.receive(m, 100.0)
    assert relay.relay_entries(101.0, silent_after=5.0) == []
    entries = relay.relay_entries(106.0, silent_after=5.0)
    assert [e.robot_id for e in entries] == ['a'] and entries[0].n_included == 5
    late = _ledger('late')
    builder = ContributionBuilder('late', SIG)
    msg = decode(encode(relay.snapshot_message(builder, 106.0, 5.0)))
    late.receive(msg, 0.0)
    late.receive(msg, 0.0)
    assert late.counters['snapshots applied'] == 1 and late.counters['snapshots redundant'] == 1
    # relayed at the session's step: exactly what the relaying ledger holds
    np.testing.assert_allclose(late.team_sum, relay.team_sum, atol=1e-9)
    np.testing.assert_allclose(late.team_sum, own_a, atol=0.25)


def test_a_fixed_step_survives_the_layout_exactly_and_a_large_peak_widens_it():
    builder = ContributionBuilder('a', SIG, step=0.5)
    m = builder.increment(np.linspace(-3.0, 3.0, SIG.n_cells), 0, 1)
    assert m.entries[0].scale == 0.5
    np.testing.assert_array_equal(decode(encode(m)).entries[0].values, m.entries[0].values)
    big = builder.increment(np.linspace(-300.0, 300.0, SIG.n_cells), 1, 2)
    assert big.entries[0].scale == pytest.approx(297.0 / 127, rel=1e-3)   # no clipping
    np.testing.assert_allclose(builder.published, np.linspace(-300.0, 300.0, SIG.n_cells),
                               atol=big.entries[0].scale / 2 * 1.001)


def test_team_log_odds_add_the_own_grid_without_its_baseline():
    base = np.full(SIG.n_cells, 2.0)
    builder = ContributionBuilder('a', SIG, baseline=base)
    own = base + 1.0
    m = builder.increment(own, 0, 1)
    np.testing.assert_allclose(m.entries[0].values, 1.0, rtol=1e-6)
    ledger = _ledger()
    assert ledger.team_log_odds(own, base) == pytest.approx(np.ones(SIG.n_cells))


class _Lookup:
    """What ``SpatialLikelihood.last_pair_tables`` pairs a table with: the pair's geometry."""

    def __init__(self, a, b, n=16):
        self.pos_a, self.pos_b, self.max_delay, self.n_table = np.array(a, float), np.array(b, float), 0.01, n


class _Store:
    """Counts packets like ``FloorReflection.n_packets``."""

    n_packets = 0


def test_floor_tables_travel_once_per_geometry_and_sum_per_geometry():
    builder = ContributionBuilder('a', SIG)
    store = _Store()
    lk = _Lookup([0, 0, 1], [0.3, 0, 1])
    for value in (1.0, 2.0):                     # two packets of one geometry: summed
        store.n_packets += 1
        builder.note_packet(store, [(lk, np.full(16, value))])
    builder.note_packet(store, [(lk, np.full(16, 9.0))])    # not added to the store: not collected
    store.n_packets += 1
    builder.note_packet(store, [(_Lookup([1, 0, 1], [1.3, 0, 1]), np.ones(16))])   # a new geometry
    msg = decode(encode(builder.increment(np.ones(SIG.n_cells), 0, 1)))
    assert len(msg.entries[0].floor) == 2
    ledger = _ledger()
    ledger.receive(msg, 0.0)
    ledger.receive(msg, 0.0)                                # a duplicate brings no floor again
    groups = ledger.take_floor()
    assert [len(g) for g in groups] == [1, 1] and ledger.take_floor() == []
    np.testing.assert_allclose(groups[0][0].table, 3.0, rtol=1e-2)
    np.testing.assert_array_equal(groups[1][0].pos_a, [1, 0, 1])
    snap = decode(encode(TeamMessage(SNAPSHOT, SIG, [builder.own_entry(1.0)])))
    late = _ledger('late')
    late.receive(snap, 0.0)
    assert [len(g) for g in late.take_floor()] == [1, 1]
