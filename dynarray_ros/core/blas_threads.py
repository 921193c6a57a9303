# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
One BLAS/OpenMP thread per process unless the user says otherwise; import before numpy.

The nodes run side by side (simulator, mic_localizer, source_localizer on one robot computer) and each
does many small matrix products per packet. A multi-threaded OpenBLAS then spins threads on cores the
other nodes need: measured on a 2-core machine, a (32 x 64) @ (64 x 1861) product took 0.80 ms with the
default threads and 0.17 ms with one. Setting ``OPENBLAS_NUM_THREADS`` etc. in the environment before
starting a node overrides this default.
"""

import os
import sys
import warnings

for _var in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ.setdefault(_var, '1')
if 'numpy' in sys.modules:
    warnings.warn('dynarray_ros.core.blas_threads imported after numpy: the BLAS thread count is '
                  'already fixed for this process', RuntimeWarning, stacklevel=2)
