# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""core.blas_threads: one BLAS/OpenMP and one OpenCV thread unless the environment says otherwise."""

import os
import subprocess
import sys

from dynarray_ros.core.blas_threads import THREAD_VARIABLES

#: what the child prints: each variable, then OpenCV's thread count once cv2 is imported
PROBE = ('import dynarray_ros.core.blas_threads, os; import cv2; '
         'print(*[os.environ[v] for v in {names!r}], cv2.getNumThreads())')


def run_probe(code, **env):
    """Run ``code`` in a fresh interpreter with ``env`` on top of an environment without the variables."""
    base = {k: v for k, v in os.environ.items() if k not in THREAD_VARIABLES}
    out = subprocess.run([sys.executable, '-c', code], env=dict(base, **env), capture_output=True, text=True,
                         timeout=120, check=True)
    return out.stdout.split(), out.stderr


def test_one_thread_each_by_default_and_opencv_uses_it():
    values, _ = run_probe(PROBE.format(names=THREAD_VARIABLES))
    assert values == ['1'] * (len(THREAD_VARIABLES) + 1)


def test_the_environment_overrides_the_default():
    values, _ = run_probe(PROBE.format(names=THREAD_VARIABLES), OPENBLAS_NUM_THREADS='2',
                          OPENCV_FOR_THREADS_NUM='2')
    named = dict(zip(THREAD_VARIABLES, values))
    assert named['OPENBLAS_NUM_THREADS'] == '2' and named['OMP_NUM_THREADS'] == '1'
    assert named['OPENCV_FOR_THREADS_NUM'] == '2' and values[-1] == '2'


def test_imported_after_cv2_it_warns():
    _, err = run_probe('import cv2; import dynarray_ros.core.blas_threads')
    assert 'imported after cv2' in err
