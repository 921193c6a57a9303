# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Giving freed memory back to the system after a burst: glibc keeps freed heap pages for reuse.

A burst of large messages (audio packets or images of several MB, held by a queue and then freed) leaves
the process's resident size at its peak: the C allocator keeps the freed pages of its arenas, the
messages' buffers (allocated by the middleware and numpy in many threads) among them. `BurstRelease`
watches the bytes a queue holds (and the size of messages refused unheld, :meth:`BurstRelease.spike`)
and, once a queue that held more than ``threshold`` bytes has drained below a quarter of that, asks the
allocator to return its free pages (glibc ``malloc_trim``; nothing where the C library has none).
Called from one timer.
"""

import ctypes
import ctypes.util
from typing import Optional

#: bytes a queue must have held for its draining to be worth a trim (a trim walks the whole heap)
DEFAULT_THRESHOLD = 16 << 20


def _malloc_trim():
    """Return the C library's ``malloc_trim`` (int -> int), or None where it has none (not glibc)."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library('c') or None)
        trim = libc.malloc_trim
    except (OSError, AttributeError):
        return None
    trim.argtypes = [ctypes.c_size_t]
    trim.restype = ctypes.c_int
    return trim


class BurstRelease:
    """
    Return freed memory to the system once a queue has drained after holding a burst (module docstring).

    Parameters
    ----------
    threshold : int
        Bytes a queue must have held before its draining triggers a release.

    """

    def __init__(self, threshold: int = DEFAULT_THRESHOLD):
        self.threshold = int(threshold)
        self.n_releases = 0
        self._peak = 0
        self._trim = _malloc_trim()

    @property
    def available(self) -> bool:
        """True where the C library can give memory back (glibc)."""
        return self._trim is not None

    def spike(self, nbytes: int):
        """Note a message of ``nbytes`` that passed through without being held (e.g. refused as oversize)."""
        self._peak = max(self._peak, int(nbytes))

    def update(self, held_bytes: int) -> Optional[bool]:
        """
        Take the bytes a queue holds now; release memory when a burst has drained.

        Returns None when nothing was due, else whether memory was returned to the system.
        """
        held = int(held_bytes)
        self._peak = max(self._peak, held)
        if self._peak < self.threshold or held > self._peak // 4:
            return None
        self._peak = held
        self.n_releases += 1
        return bool(self._trim(0)) if self._trim is not None else False
