# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Starting this package's node executables as separate processes, on a private, loopback-only ROS network.

A command (``demo``) that runs several nodes finds each executable next to itself (the installed
``lib/dynarray_ros``), else through ``ros2 run``, else as ``python -m dynarray_ros.ros.<name>``, and gives
every process the same environment: loopback-only discovery and a private ``ROS_DOMAIN_ID`` unless the
caller's environment sets them, unbuffered output for the logs.
"""

import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import time

# a private domain id when none is set: 30 + pid mod 60, so concurrent runs rarely share one, and ids stay
# clear of 0 (the ROS default) and of the 100..199 the test suite claims
PRIVATE_DOMAIN_BASE = 30
PRIVATE_DOMAIN_COUNT = 60
# s the processes get to exit after SIGINT before they are killed
STOP_GRACE_S = 5.0


def node_command(name, ros_args=()):
    """Command line that starts executable ``name`` of this package, with ROS arguments ``ros_args``."""
    here = Path(sys.argv[0]).resolve().parent
    exe = here / name
    if exe.is_file() and os.access(exe, os.X_OK):
        cmd = [str(exe)]
    elif shutil.which('ros2'):
        cmd = ['ros2', 'run', 'dynarray_ros', name]
    else:
        cmd = [sys.executable, '-m', f'dynarray_ros.ros.{name}']
    return cmd + (['--ros-args', *ros_args] if ros_args else [])


def private_environment(environ=None):
    """Environment for the processes: loopback discovery and a private domain unless set."""
    env = dict(os.environ if environ is None else environ)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    if not env.get('ROS_DOMAIN_ID'):
        env['ROS_DOMAIN_ID'] = str(PRIVATE_DOMAIN_BASE + os.getpid() % PRIVATE_DOMAIN_COUNT)
    env.setdefault('PYTHONUNBUFFERED', '1')
    return env


class NodeProcesses:
    """
    Node processes started with one environment, each logging to ``<log_dir>/<name>.log``.

    Parameters
    ----------
    env : dict
        Environment of every process (see :func:`private_environment`).
    log_dir : Path
        Folder of the logs (created).

    """

    def __init__(self, env, log_dir):
        self.env = env
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.procs = {}

    def start(self, name, ros_args=(), label=None):
        """Start executable ``name`` with ``ros_args`` as ``label`` (default: the name); its command line."""
        cmd = node_command(name, ros_args)
        label = label or name
        log = open(self.log_dir / f'{label}.log', 'w')
        self.procs[label] = subprocess.Popen(cmd, env=self.env, stdout=log, stderr=subprocess.STDOUT)
        return cmd

    def failed(self):
        """Names of the processes that exited with a non-zero status."""
        return [n for n, p in self.procs.items() if p.poll() not in (None, 0)]

    def exited(self, name):
        """Whether process ``name`` has exited."""
        return self.procs[name].poll() is not None

    def stop(self):
        """SIGINT every running process; kill those still running `STOP_GRACE_S` later."""
        for p in self.procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        deadline = time.monotonic() + STOP_GRACE_S
        for p in self.procs.values():
            try:
                p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
