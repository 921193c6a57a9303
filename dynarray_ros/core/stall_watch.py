# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
A stall: a node that keeps receiving input but uses none of it for a while says so, with the reason.

The node tells `StallWatch` when an input arrived (:meth:`StallWatch.received`) and when one was used
(:meth:`StallWatch.used`: processed by its worker, whatever the outcome). :meth:`StallWatch.check` returns a
message once input received after the last use has waited ``timeout`` s unused; the node raises its
status to ERROR with it (``core.diagnostics``). The first use after a stall ends it. Wall times in
monotonic s; thread-safe (the executor receives, the worker uses, the diagnostics timer checks).
"""

import threading
from typing import Optional

#: wall s input may go unused before a node reports a stall, unless its ``stall_timeout`` says otherwise:
#: longer than every wait a packet or image may do on purpose (odom_wait, mic_wait, progress_timeout)
DEFAULT_STALL_TIMEOUT_S = 10.0


class StallWatch:
    """
    Input received versus input used (module docstring).

    Parameters
    ----------
    what : str
        The input, plural ("audio packets", "images"), for the message.

    """

    def __init__(self, what: str):
        self.what = what
        self.n_stalls = 0             # stalls seen (each counted once, when it starts)
        self._lock = threading.Lock()
        self._waiting_since = None    # wall time of the first input received after the last use
        self._received = 0            # inputs received since the last use
        self._stalled = False

    def received(self, now: float):
        """Note an input that arrived at wall ``now``."""
        with self._lock:
            if self._waiting_since is None:
                self._waiting_since = float(now)
            self._received += 1

    def used(self, now: float):
        """Note an input used at wall ``now``: input received before it is no longer waiting."""
        with self._lock:
            self._waiting_since = None
            self._received = 0
            self._stalled = False

    def check(self, now: float, timeout: float, detail: str = '') -> Optional[str]:
        """
        Return the stall message when input has waited ``timeout`` s or more unused, else None.

        The message stays the same while one stall lasts (a status condition); :meth:`amount` says how much.
        """
        with self._lock:
            if self._waiting_since is None or now - self._waiting_since < timeout:
                return None
            if not self._stalled:
                self._stalled = True
                self.n_stalls += 1
        text = f'stalled: {self.what} received but none used for stall_timeout ({timeout:g} s)'
        return text + (f': {detail}' if detail else '')

    def amount(self, now: float) -> str:
        """Say how many inputs have waited unused and for how long ('' when none waits)."""
        with self._lock:
            if self._waiting_since is None:
                return ''
            return f'{self._received} {self.what} unused for {now - self._waiting_since:.1f} s'
