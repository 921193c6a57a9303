# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
One input's timeline: a stamp far ahead of it or far behind it is held, and taken only once confirmed.

Every buffer and ordering rule that keeps "the newest stamp" (pose buffers, the image progress, the
images' copy check) asks a `Timeline` first. A stamp within ``max_ahead_s`` ahead of the newest and
``max_behind_s`` behind it is ``OK``. One outside is a *candidate*: refused (``AHEAD`` or ``BEHIND``, with
the reason) and remembered. When ``confirm`` consecutive candidates agree with each other (each within
``max_ahead_s`` of the one before it: a consistent new timeline, e.g. a replay that looped or a restarted
simulator) the timeline is *re-anchored* on them (``REANCHOR``: the caller takes the held stamps). An ``OK``
stamp forgets the candidates, so one absurd stamp among good ones never moves the timeline.

Recovery bound: after a jump of the data's clock, the input is refused for ``confirm - 1`` messages and
taken from the ``confirm``-th on. Stamps in s; not thread-safe (the caller's lock).
"""

from dataclasses import dataclass
import math
from typing import List, Tuple

OK, AHEAD, BEHIND, REANCHOR = 'ok', 'ahead', 'behind', 'reanchor'
#: consecutive consistent stamps that confirm a new timeline by default (a single absurd stamp never does)
DEFAULT_CONFIRM = 3


@dataclass(frozen=True)
class Verdict:
    """What a stamp is: ``kind`` (OK, AHEAD, BEHIND, REANCHOR), ``message`` ('' when OK), ``held`` stamps."""

    kind: str
    message: str = ''
    held: Tuple[float, ...] = ()

    @property
    def take(self) -> bool:
        """True when the stamp may be used (OK, or the stamp that re-anchored the timeline)."""
        return self.kind in (OK, REANCHOR)


class Timeline:
    """
    The newest stamp of one input, guarded against jumps (module docstring).

    Parameters
    ----------
    what : str
        Names the input in the messages ("odometry", "image progress", ...).
    max_ahead_s : float
        s a stamp may lie ahead of the newest one; also the largest step between two candidates.
    max_behind_s : float
        s a stamp may lie behind the newest one (out-of-order delivery within it is fine).
    confirm : int
        Consecutive consistent candidates that re-anchor the timeline.

    Attributes
    ----------
    newest : float
        The newest stamp taken (-inf before the first).
    counts : dict[str, int]
        Stamps refused ahead / behind and re-anchors.

    """

    def __init__(self, what: str, max_ahead_s: float, max_behind_s: float, confirm: int = DEFAULT_CONFIRM):
        if not (max_ahead_s > 0 and max_behind_s > 0):
            raise ValueError(f'max_ahead_s and max_behind_s must be > 0, got {max_ahead_s}, {max_behind_s}')
        if int(confirm) < 1:
            raise ValueError(f'confirm must be >= 1, got {confirm}')
        self.what = what
        self.max_ahead_s = float(max_ahead_s)
        self.max_behind_s = float(max_behind_s)
        self.confirm = int(confirm)
        self.newest = -math.inf
        self.counts = {AHEAD: 0, BEHIND: 0, REANCHOR: 0}
        self._held: List[float] = []

    @property
    def n_held(self) -> int:
        """Candidates held now (the latest consistent run)."""
        return len(self._held)

    def reset(self):
        """Forget the timeline: the next stamp anchors it (counts are kept)."""
        self.newest = -math.inf
        self._held = []

    def judge(self, stamp: float) -> Verdict:
        """Judge ``stamp`` (s, finite); an OK or re-anchoring stamp advances `newest`."""
        stamp = float(stamp)
        newest = self.newest
        if newest == -math.inf or newest - self.max_behind_s <= stamp <= newest + self.max_ahead_s:
            self._held = []
            self.newest = max(self.newest, stamp)
            return Verdict(OK)
        if self._held and abs(stamp - self._held[-1]) > self.max_ahead_s:
            self._held = []  # not consistent with the candidates before it: a new candidate run
        self._held.append(stamp)
        if len(self._held) >= self.confirm:
            held, self._held = tuple(self._held), []
            self.counts[REANCHOR] += 1
            old, self.newest = self.newest, max(held)
            return Verdict(REANCHOR, f'{self.what} re-anchored: {len(held)} consistent stamps from '
                                     f'{held[0]:.6f} s, {held[0] - old:+.3f} s from the previous newest '
                                     f'stamp {old:.6f} s (a restarted source or a replay that looped)', held)
        kind = AHEAD if stamp > self.newest else BEHIND
        self.counts[kind] += 1
        limit = self.max_ahead_s if kind == AHEAD else self.max_behind_s
        return Verdict(kind, f'{self.what} stamp {stamp:.6f} s is {abs(stamp - self.newest):.3f} s '
                             f'{kind} of the newest ({self.newest:.6f} s; limit {limit:g} s): refused until '
                             f'{self.confirm} consistent stamps confirm a new timeline')
