# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
When a fusion node saves its evidence grid, and what it reports: restore once, save when changed.

The file format and the atomic write are ``acoustics.grid_persistence``; this is the policy around it:
restore once, when the world frame is known (the fusion node: at its first pose; a corrupt file, or one for
another grid or world frame, is set aside and reported, never used), save every ``period`` wall seconds and
at shutdown in that frame, but only when the grid changed since the last save, never before the restore,
and never write an empty grid over a missing file. Outcomes go to a ``core.diagnostics.Diagnostics`` and to
``log(level, text)`` with ``level`` one of 'info', 'warning', 'error'.
"""

import threading
import time
from typing import Callable, Optional

from dynarray_ros.acoustics import grid_persistence
from dynarray_ros.core.diagnostics import ERROR, WARN


class EvidenceAutosave:
    """
    Restores and saves one evidence grid (module docstring).

    Parameters
    ----------
    path : str
        The file; empty: no persistence (every method does nothing).
    evidence : acoustics.evidence_grid.EvidenceGrid
        The grid (read under ``lock``).
    diag : core.diagnostics.Diagnostics
        Where counters and values go.
    log : callable(level, text)
        Where messages go.
    lock : threading.Lock, optional
        Held while the grid is read for saving (the node holds it while it updates or resets the grid).

    """

    def __init__(self, path: str, evidence, diag, log: Callable[[str, str], None],
                 lock: Optional[threading.Lock] = None):
        self.path = path
        self.evidence = evidence
        self.diag = diag
        self.log = log
        self.lock = lock or threading.Lock()
        self._saved_updates = None
        self._last_save = time.monotonic()
        self.world_frame = None

    def restore(self, world_frame: str):
        """Load the file into the grid if it is there, valid and in ``world_frame``; report what happened."""
        self.world_frame = world_frame
        if not self.path:
            return
        result = grid_persistence.load_evidence(self.path, self.evidence, world_frame)
        self.diag.set_value('persistence', result.status)
        self.diag.set_value('persistence message', result.message)
        if result.status in (grid_persistence.CORRUPT, grid_persistence.MISMATCHED):
            self.diag.count('saved grid refused')
            self.diag.report(WARN, f'saved evidence grid {result.status}', time.monotonic())
            self.log('warning', result.message)
        else:
            self.log('info', result.message)
        self._saved_updates = int(self.evidence.n_updates) if result.loaded else None

    def save_when_due(self, period_s: float):
        """Save if ``period_s`` wall seconds passed since the last attempt."""
        if self.path and time.monotonic() - self._last_save >= period_s:
            self._last_save = time.monotonic()
            self.save()

    def save(self, final: bool = False):
        """Save the grid now if it changed since the last save; with ``final``, log where it went."""
        if not self.path or self.world_frame is None:
            return  # no persistence, or not restored yet: a save would replace the file unread
        with self.lock:
            updates = int(self.evidence.n_updates)
            if updates == self._saved_updates or (updates == 0 and self._saved_updates is None):
                return  # unchanged, or nothing learnt yet (no empty file written over a missing one)
            try:
                grid_persistence.save_evidence(self.path, self.evidence, self.world_frame)
            except (OSError, TypeError) as exc:  # PersistError is an OSError
                self.diag.count('evidence save failures')
                self.diag.report(ERROR, 'evidence grid not saved', time.monotonic())
                self.log('error', f'evidence grid not saved: {exc}')
                return
        self._saved_updates = updates
        self.diag.count('evidence saves')
        self.diag.set_value('saved evidence updates', updates)
        if final:
            self.log('info', f'evidence grid saved to {self.path} ({updates} updates)')
