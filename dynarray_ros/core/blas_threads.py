# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
One BLAS/OpenMP thread and one OpenCV thread per process unless the user says otherwise; import first.

The nodes run side by side (simulator, mic_localizer, source_localizer on one robot computer) and each
does many small matrix products per packet or image. A multi-threaded OpenBLAS then spins threads on
cores the other nodes need: measured on a 2-core machine, a (32 x 64) @ (64 x 1861) product took 0.80 ms
with the default threads and 0.17 ms with one. OpenCV's thread pool (``parallel_for``, a thread per core)
does the same in the marker detection: on a loaded 2-core machine each parallel call waits for a helper
thread another process holds the core of. Measured through the installed mic_localizer and
source_localizer with a 30 fps camera at a load of 15-18 (bench/latency.py, one run after the other): the
mic_localizer took 0.51 CPU s per s with two threads each and 0.38 with one, and the packet latency p99
was 1046 and 240 ms. Setting ``OPENBLAS_NUM_THREADS``, ``OMP_NUM_THREADS``, ``MKL_NUM_THREADS`` or
``OPENCV_FOR_THREADS_NUM`` in the environment before starting a node overrides this default.
"""

import os
import sys
import warnings

#: the thread-count variables of the numeric libraries, each read when its library starts its threads
THREAD_VARIABLES = ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS', 'OPENCV_FOR_THREADS_NUM')

for _var in THREAD_VARIABLES:
    os.environ.setdefault(_var, '1')
for _module in ('numpy', 'cv2'):
    if _module in sys.modules:
        warnings.warn(f'dynarray_ros.core.blas_threads imported after {_module}: its thread count is '
                      'already fixed for this process', RuntimeWarning, stacklevel=2)
