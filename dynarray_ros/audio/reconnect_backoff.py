# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Waits between attempts to re-open a lost device: doubling from an initial wait up to a cap."""


class ReconnectBackoff:
    """
    Exponential back-off: ``initial_s, 2 initial_s, 4 initial_s, ...`` capped at ``max_s``.

    Parameters
    ----------
    initial_s : float
        Wait before the first attempt, s (> 0).
    max_s : float
        Longest wait, s (>= ``initial_s``).

    """

    def __init__(self, initial_s: float, max_s: float):
        if not 0 < initial_s <= max_s:
            raise ValueError(f'need 0 < initial_s <= max_s, got {initial_s}, {max_s}')
        self.initial_s = float(initial_s)
        self.max_s = float(max_s)
        self.wait_s = self.initial_s

    def next_wait(self) -> float:
        """Return the wait before the coming attempt, s; the one after it is twice as long (up to the cap)."""
        wait = self.wait_s
        self.wait_s = min(2 * wait, self.max_s)
        return wait

    def reset(self) -> None:
        """Start the next back-off from the initial wait (the device worked again)."""
        self.wait_s = self.initial_s
