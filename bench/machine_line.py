# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The machine line every bench prints: CPU model, core count, load and a measured memory bandwidth.

Absolute times move with the machine (machines of one class differ by several times, and a machine
shared with other work is slower while it is busy), so every bench prints this line next to its
figures::

    from machine_line import machine_line  # noqa: E402  (bench/ is the script's directory)
    print(machine_line())
"""

import os
from pathlib import Path
import platform
import time

import numpy as np

# bytes copied per bandwidth trial: far beyond any cache of the machines this runs on (L3 <= 0.5 GB is
# rare on small robot computers, and a copy both reads and writes the array)
_BANDWIDTH_BYTES = 64 * 2 ** 20
# trials of the copy; the median is reported
_BANDWIDTH_TRIALS = 5


def cpu_model():
    """Return the CPU model name (Linux ``/proc/cpuinfo``; ``platform.processor()`` elsewhere)."""
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.lower().startswith('model name'):
                return line.split(':', 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or 'unknown CPU'


def memory_bandwidth_gbs(n_bytes=_BANDWIDTH_BYTES, trials=_BANDWIDTH_TRIALS):
    """
    Measured memory bandwidth, GB/s (1e9 bytes/s): a numpy copy of ``n_bytes``, read + written, median.

    One thread; on a busy machine it is what this process gets at that moment, like the bench figures.
    """
    src = np.ones(n_bytes // 8)
    dst = np.empty_like(src)
    np.copyto(dst, src)            # fault the pages in before timing
    times = []
    for _ in range(int(trials)):
        t0 = time.perf_counter()
        np.copyto(dst, src)
        times.append(time.perf_counter() - t0)
    return 2.0 * src.nbytes / float(np.median(times)) / 1e9


def load_average():
    """Return the 1, 5 and 15 minute load averages (zeros where the OS does not report them)."""
    try:
        return os.getloadavg()
    except OSError:
        return (0.0, 0.0, 0.0)


def machine_line():
    """One line: CPU model, core count, load (1/5/15 min) and the memory bandwidth measured now."""
    load = load_average()
    return (f'machine: {cpu_model()}, {os.cpu_count()} cores, load {load[0]:.2f}/{load[1]:.2f}/{load[2]:.2f} '
            f'(1/5/15 min), memory bandwidth {memory_bandwidth_gbs():.1f} GB/s (one-thread copy of '
            f'{_BANDWIDTH_BYTES // 2 ** 20} MB, read + write); absolute times move with the machine')
