# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Team evidence: robots share their log-odds evidence in the common world frame and add each other's.

Why evidence and not samples: channels of different robots are not sample-synchronised (separate A/Ds and
clocks), so no GCC-PHAT pair spans two robots; each robot's inverse-sensor-model log-odds are independent
evidence in the same world grid, and log-odds add (docs/team.md has the numbers).

Each increment also carries the floor-reflection tables (``acoustics.floor_reflection``) of the
geometries measured in its interval: the sub-cell refinement scores candidate points with them, and a
team-mate's geometries are what one robot's own store lacks. Each is added to a store once.

`ContributionBuilder` (one per robot start) turns the robot's own log-odds into numbered increments: each
is the own grid minus what was already published, quantized as receivers decode it
(``team_packet.quantized``), so quantization errors do not accumulate (the published sum stays within half
a quantization step of the own grid) and forgetting, which shrinks the own grid, is carried along too.

`TeamLedger` (one per robot) applies every (robot, session, seq) once, whatever arrives twice, late or out
of order, keeps each session's cumulative contribution and gives the team sum. A snapshot (a session's
cumulative through ``seq``) replaces that session's contribution when it includes increments the ledger
lacks, so a robot that joins late gets each team-mate's evidence once. Contributions apply on arrival;
their stamps are informative only, so clocks that disagree by seconds change nothing for static sources.
Without forgetting the sum is commutative (order and lateness do not matter); with forgetting each robot
forgets its own evidence, and a silent robot's last contribution stays as it was.
"""

from collections import deque
from dataclasses import dataclass, field
import secrets
from typing import Dict, List, Optional, Set, Tuple

import numpy as np

from dynarray_ros.acoustics.team_packet import (dequantize, FloorTable, floor_groups, GridSignature,
                                                INCREMENT, quantize, SNAPSHOT, TeamEntry, TeamMessage)

#: increments kept individually per session so a later snapshot can replace the older ones (about a
#: minute at 1 s intervals); older ones are folded into the session's base
MAX_RECENT = 64
#: default quantization step of the increments and snapshots (log-odds): the published sum stays within
#: half of it of the own grid; a source cell gains up to 4.6 per packet, so it costs no accuracy, and at
#: the default grid it halves the bytes of a peak-scaled 8-bit increment (docs/team.md)
DEFAULT_STEP = 0.5
#: floor-reflection geometries kept per session for snapshots and relays (the store's own default bound)
MAX_FLOOR_GROUPS = 64
COUNTER_NAMES = ('increments applied', 'duplicates', 'out of order', 'own echoes', 'refused grid',
                 'snapshots applied', 'snapshots redundant', 'snapshots older than folded', 'folded')
SessionKey = Tuple[str, int]


def new_session() -> int:
    """Return a random 63-bit session id (a restarted robot is a new session)."""
    return secrets.randbits(63)


class ContributionBuilder:
    """
    A robot's own evidence as numbered increments (and its cumulative for snapshots).

    Parameters
    ----------
    robot_id : str
    signature : GridSignature
        The grid the own log-odds live in.
    baseline : ndarray (n_cells,) or None
        Own log-odds not to publish (e.g. restored from disk at start); None: zeros.
    session : int or None
        None: a new random session.
    bits : int
        Integer width of the increments (``team_packet.BITS``).
    step : float
        Quantization step (log-odds) of the increments and snapshots; 0: from each one's peak.

    """

    def __init__(self, robot_id: str, signature: GridSignature, baseline=None, session: Optional[int] = None,
                 bits: int = 8, step: float = DEFAULT_STEP):
        self.robot_id = str(robot_id)
        self.signature = signature
        self.session = new_session() if session is None else int(session)
        self.bits = int(bits)
        self.step = float(step)
        n = signature.n_cells
        self.baseline = np.zeros(n) if baseline is None else np.array(baseline, dtype=np.float64)
        self.published = np.zeros(n)     # sum of the published increments as receivers decode them
        self.next_seq = 0
        self._floor = []                 # geometries of the coming increment: lists of FloorTable
        self._floor_packets = 0
        self.floor_history = deque(maxlen=MAX_FLOOR_GROUPS)

    def note_packet(self, floor_store, pair_tables):
        """
        Collect a packet's pair tables when it was added to ``floor_store`` (a FloorReflection or None).

        ``pair_tables``: ``SpatialLikelihood.last_pair_tables``. Consecutive packets of one geometry are
        summed, as the store does.
        """
        if floor_store is None or floor_store.n_packets == self._floor_packets:
            return
        self._floor_packets = floor_store.n_packets
        last = self._floor[-1] if self._floor else None
        if last is not None and len(last) == len(pair_tables) and all(
                np.array_equal(t.pos_a, lk.pos_a) and np.array_equal(t.pos_b, lk.pos_b)
                and t.max_delay == lk.max_delay and t.n_table == lk.n_table
                for t, (lk, _) in zip(last, pair_tables)):
            for t, (_, table) in zip(last, pair_tables):
                t.table[:] += table
            return
        group = len(self._floor)
        self._floor.append([FloorTable(self.next_seq, group, np.array(lk.pos_a, float),
                                       np.array(lk.pos_b, float), float(lk.max_delay),
                                       np.array(table, dtype=np.float32)) for lk, table in pair_tables])

    def increment(self, log_odds, stamp_start: float, stamp_end: float) -> TeamMessage:
        """
        Return the next increment: own ``log_odds`` (n_cells,) minus baseline minus what was published.

        ``stamp_start``, ``stamp_end`` s: the packets it covers. The increment counts as published.
        """
        delta = np.asarray(log_odds, dtype=np.float64) - self.baseline - self.published
        q, scale = quantize(delta, self.bits, self.step)
        values = dequantize(q, scale)
        self.published += values
        floor = tuple(t for g in self._floor for t in g)
        self.floor_history.extend(self._floor)
        self._floor = []
        entry = TeamEntry(self.robot_id, self.session, self.next_seq, 1, float(stamp_start), float(stamp_end),
                          values, self.bits, floor, scale)
        self.next_seq += 1
        return TeamMessage(INCREMENT, self.signature, [entry])

    def own_entry(self, stamp: float) -> Optional[TeamEntry]:
        """Return this session's cumulative (16-bit) through the last increment, or None before the first."""
        if self.next_seq == 0:
            return None
        return TeamEntry(self.robot_id, self.session, self.next_seq - 1, self.next_seq, float('nan'),
                         float(stamp), self.published.astype(np.float32), 16,
                         tuple(t for g in self.floor_history for t in g), self.step)


@dataclass
class _Session:
    """What a ledger holds of one (robot, session)."""

    base: np.ndarray                 # the last applied snapshot plus folded increments
    total: np.ndarray                # base + the recent increments: the session's contribution
    base_seq: int = -1               # seqs <= this are in base through a snapshot
    base_count: int = 0              # increments that snapshot contained
    folded_through: int = -1         # highest seq folded into base
    recent: Dict[int, np.ndarray] = field(default_factory=dict)
    applied: Set[int] = field(default_factory=set)   # applied seqs > base_seq
    last_arrival: float = 0.0
    top_seq: int = -1
    step: float = 0.0                # largest quantization step of its contributions: relays keep it
    floor_seqs: Set[int] = field(default_factory=set)   # seqs whose floor tables were taken
    floor_history: deque = field(default_factory=lambda: deque(maxlen=MAX_FLOOR_GROUPS))

    def accounted_through(self, seq: int) -> int:
        """Increments with seq <= ``seq`` this session holds (a snapshot's and the applied ones)."""
        return self.base_count + sum(1 for q in self.applied if q <= seq)


class TeamLedger:
    """
    The team-mates' contributions to one grid, each applied once (module docstring).

    Parameters
    ----------
    signature : GridSignature
        The own grid; contributions for another are refused with the reason.
    own : (robot_id, session)
        The own session, whose echoes are ignored (an earlier session of the own robot is a team-mate).
    max_recent : int
        Increments kept individually per session.

    """

    def __init__(self, signature: GridSignature, own: SessionKey, max_recent: int = MAX_RECENT):
        self.signature = signature
        self.own = (str(own[0]), int(own[1]))
        self.max_recent = int(max_recent)
        self.sessions: Dict[SessionKey, _Session] = {}
        self.team_sum = np.zeros(signature.n_cells)
        self.counters = dict.fromkeys(COUNTER_NAMES, 0)
        self._new_floor = []

    def receive(self, message: TeamMessage, arrival: float) -> List[str]:
        """
        Apply a decoded message (``arrival``: monotonic s); returns notes on what was not applied.

        A message for another grid changes nothing and is counted under 'refused grid'.
        """
        why = self.signature.mismatch(message.signature)
        if why:
            self.counters['refused grid'] += 1
            return [f'contribution for another grid refused: {why}']
        notes = []
        for e in message.entries:
            if (e.robot_id, e.session) == self.own:
                self.counters['own echoes'] += 1
                continue
            s = self._session((e.robot_id, e.session))
            s.last_arrival = max(s.last_arrival, float(arrival))
            note = self._increment(s, e) if message.kind == INCREMENT else self._snapshot(s, e)
            if note:
                notes.append(note)
            self._take_floor(s, e.floor)
        return notes

    def _take_floor(self, s: _Session, tables):
        """Keep the floor geometries of seqs not seen before (for ``take_floor`` and relays)."""
        seen = set()
        for group in floor_groups(tables):
            seq = group[0].seq
            if seq in s.floor_seqs:
                continue
            seen.add(seq)
            s.floor_history.append(group)
            self._new_floor.append(group)
        s.floor_seqs |= seen

    def take_floor(self):
        """
        Return the floor geometries received since the last call, each once: lists of FloorTable.

        Each list is one geometry's pairs, as ``FloorReflection.add`` takes them:
        ``store.add([(t, t.table) for t in group])``.
        """
        out, self._new_floor = self._new_floor, []
        return out

    def _session(self, key: SessionKey) -> _Session:
        if key not in self.sessions:
            n = self.signature.n_cells
            self.sessions[key] = _Session(np.zeros(n), np.zeros(n))
        return self.sessions[key]

    def _increment(self, s: _Session, e: TeamEntry) -> str:
        if e.seq <= s.base_seq or e.seq in s.applied:
            self.counters['duplicates'] += 1
            return ''
        if e.seq < s.top_seq:
            self.counters['out of order'] += 1
        s.top_seq = max(s.top_seq, e.seq)
        s.step = max(s.step, e.scale)
        s.applied.add(e.seq)
        s.recent[e.seq] = e.values
        s.total += e.values
        self.team_sum += e.values
        self.counters['increments applied'] += 1
        while len(s.recent) > self.max_recent:
            oldest = min(s.recent)
            s.base += s.recent.pop(oldest)
            s.folded_through = max(s.folded_through, oldest)
            self.counters['folded'] += 1
        return ''

    def _snapshot(self, s: _Session, e: TeamEntry) -> str:
        if e.seq <= s.base_seq or e.n_included <= s.accounted_through(e.seq):
            self.counters['snapshots redundant'] += 1
            return ''
        if e.seq < s.folded_through:
            self.counters['snapshots older than folded'] += 1
            return (f'snapshot of {e.robot_id} through seq {e.seq} is older than its folded increments '
                    f'(through {s.folded_through}): kept the increments')
        s.recent = {q: v for q, v in s.recent.items() if q > e.seq}
        s.applied = {q for q in s.applied if q > e.seq}
        s.base = np.array(e.values, dtype=np.float64)
        s.base_seq, s.base_count = e.seq, e.n_included
        s.step = max(s.step, e.scale)
        s.top_seq = max(s.top_seq, e.seq)
        total = s.base.copy()
        for v in s.recent.values():
            total += v
        self.team_sum += total - s.total
        s.total = total
        self.counters['snapshots applied'] += 1
        return ''

    def relay_entries(self, now: float, silent_after: float) -> List[TeamEntry]:
        """
        Cumulative entries (16-bit) of the sessions silent for ``silent_after`` s at ``now`` (monotonic s).

        Their robots no longer publish snapshots, so every robot relays them: a robot that joins later
        still gets their evidence, and the ledgers (which apply a session once) keep it once. The values
        keep the session's quantization step, so a session of one step is relayed exactly.
        """
        out = []
        for (robot, session), s in sorted(self.sessions.items()):
            if now - s.last_arrival >= silent_after and s.top_seq >= 0:
                out.append(TeamEntry(robot, session, s.top_seq, s.accounted_through(s.top_seq), float('nan'),
                                     float('nan'), s.total.astype(np.float32), 16,
                                     tuple(t for g in s.floor_history for t in g), s.step))
        return out

    def team_log_odds(self, own_log_odds, baseline=None) -> np.ndarray:
        """Return the team grid (n_cells,) float64: own log-odds (minus ``baseline``) + the team sum."""
        out = np.asarray(own_log_odds, dtype=np.float64) + self.team_sum
        if baseline is not None:
            out -= baseline
        return out

    def snapshot_message(self, builder: ContributionBuilder, now: float, silent_after: float):
        """Return the snapshot to publish: own cumulative + the relayed silent sessions (or None)."""
        entries = [e for e in [builder.own_entry(now)] if e is not None]
        entries += self.relay_entries(now, silent_after)
        return TeamMessage(SNAPSHOT, self.signature, entries) if entries else None
