# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
One robot of a team: its own localizer's evidence shared, the team-mates' added, sources of the team grid.

`TeamMember` wraps a robot's `SourceLocalizer` without changing it: the localizer keeps the robot's own
evidence (its estimate *alone*), the member keeps a `team_evidence.ContributionBuilder` (the own
increments, one every ``interval_s`` of packet stamps), a `team_evidence.TeamLedger` (the team-mates'
contributions) and a team floor-reflection store holding the own and the team-mates' geometries. The
team grid is the own log-odds (minus what was restored from disk before the team started) plus the
ledger's sum; the team sources are extracted from it and refined with the team store.

Used alike by the ROS link (``ros.team_link``) and the evaluation (``evaluation.team_trials``). Not
thread-safe: the caller holds the lock it holds around its localizer.
"""

from typing import List, Optional

from dynarray_ros.acoustics.floor_reflection import EnergyCache
from dynarray_ros.acoustics.source_localization import SourceLocalizer
from dynarray_ros.acoustics.team_evidence import ContributionBuilder, DEFAULT_STEP, MAX_RECENT, TeamLedger
from dynarray_ros.acoustics.team_packet import GridSignature, TeamMessage

#: default stamp time one increment covers, s: about 5 packets of 2048 samples at 11025 Hz
DEFAULT_INTERVAL_S = 1.0


class TeamMember:
    """
    A robot's team membership (module docstring).

    Parameters
    ----------
    localizer : SourceLocalizer
        The robot's own pipeline (its ``evidence`` and ``floor`` are read, never changed).
    robot_id : str
    frame : str
        World frame of the grid (the team's common frame, e.g. ``map``).
    interval_s : float
        Packet-stamp time between two increments, s.
    bits : int
        Integer width of the increments.
    step : float
        Their quantization step (log-odds; 0: from each one's peak).
    max_recent : int
        Increments the ledger keeps individually per team-mate session.

    """

    def __init__(self, localizer: SourceLocalizer, robot_id: str, frame: str,
                 interval_s: float = DEFAULT_INTERVAL_S, bits: int = 8, step: float = DEFAULT_STEP,
                 max_recent: int = MAX_RECENT):
        self.localizer = localizer
        self.signature = GridSignature.of(localizer.grid, frame)
        self.builder = ContributionBuilder(robot_id, self.signature, baseline=localizer.evidence.log_odds,
                                           bits=bits, step=step)
        self.ledger = TeamLedger(self.signature, (self.builder.robot_id, self.builder.session), max_recent)
        self.interval_s = float(interval_s)
        refinement = localizer.refinement
        self.floor = refinement.floor_store(localizer.likelihood.speed_of_sound)
        self.cache = EnergyCache(refinement.cache_weight)
        self._own_floor_packets = 0
        self._first_stamp = None

    @property
    def robot_id(self) -> str:
        """This robot's id."""
        return self.builder.robot_id

    @property
    def session(self) -> int:
        """This start's session id."""
        return self.builder.session

    @property
    def baseline(self):
        """Own log-odds (n_cells,) the team does not get: what the localizer held when the team started."""
        return self.builder.baseline

    def own_reset(self):
        """Note that the localizer's evidence was cleared: the next increment takes it all back."""
        self.builder.baseline[:] = 0.0

    def after_packet(self, stamp: float) -> Optional[TeamMessage]:
        """
        Note the packet the localizer just processed (stamp s); the increment when one is due, else None.

        Due when the packets since the last increment span ``interval_s`` of stamps.
        """
        own = self.localizer.floor
        if own is not None and own.n_packets != self._own_floor_packets:
            self._own_floor_packets = own.n_packets
            tables = self.localizer.likelihood.last_pair_tables
            self.builder.note_packet(own, tables)
            if self.floor is not None:
                self.floor.add(tables)
        if self._first_stamp is None:
            self._first_stamp = float(stamp)
        if float(stamp) - self._first_stamp < self.interval_s:
            return None
        return self.flush(stamp)

    def flush(self, stamp: float) -> TeamMessage:
        """Return the increment of everything not yet published (e.g. at shutdown), through ``stamp`` s."""
        start = self._first_stamp if self._first_stamp is not None else float(stamp)
        self._first_stamp = None
        return self.builder.increment(self.localizer.evidence.log_odds, start, stamp)

    def receive(self, message: TeamMessage, arrival: float) -> List[str]:
        """Apply a team-mate's message (``arrival`` monotonic s); notes on what was not applied."""
        notes = self.ledger.receive(message, arrival)
        for group in self.ledger.take_floor():
            if self.floor is not None:
                self.floor.add([(t, t.table) for t in group])
        return notes

    def team_log_odds(self):
        """Return the team grid (n_cells,) float64: own evidence since the start plus the team-mates'."""
        return self.ledger.team_log_odds(self.localizer.evidence.log_odds, self.baseline)

    def sources(self):
        """Ranked source clusters of the team grid, refined with the team floor store."""
        return self.localizer.sources(self.team_log_odds(), self.floor, self.cache)

    def snapshot(self, now: float, silent_after: float) -> Optional[TeamMessage]:
        """Return the snapshot due at ``now`` (monotonic s): own cumulative and silent sessions, or None."""
        return self.ledger.snapshot_message(self.builder, now, silent_after)
