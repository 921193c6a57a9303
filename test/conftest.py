# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Shared test fixtures: loopback-only DDS on a private domain, installed executables as processes, PulseAudio.

At import (before any test can initialise rclpy) this sets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``
and a ``ROS_DOMAIN_ID`` that no other concurrently running test session on this machine holds: ids
100..199 are claimed with an exclusive ``flock`` on ``/tmp/dynarray_ros_domain_<id>.lock`` held for the
session (``DYNARRAY_TEST_DOMAIN_ID`` forces one). Processes started with :func:`ros_process` inherit it.
"""

import fcntl
import os
from pathlib import Path
import shutil
import signal
import subprocess
import time

import pytest

ROOT = Path(__file__).resolve().parents[1]
INSTALL_LIB = ROOT / 'install' / 'dynarray_ros' / 'lib' / 'dynarray_ros'
INSTALL_CONFIG = ROOT / 'install' / 'dynarray_ros' / 'share' / 'dynarray_ros' / 'config'
DOMAIN_RANGE = range(100, 200)
_domain_lock = None  # the open lock file, kept for the whole session


def _claim_domain_id():
    global _domain_lock
    forced = os.environ.get('DYNARRAY_TEST_DOMAIN_ID')
    if forced:
        return int(forced)
    start = os.getpid() % len(DOMAIN_RANGE)
    for k in range(len(DOMAIN_RANGE)):
        candidate = DOMAIN_RANGE[(start + k) % len(DOMAIN_RANGE)]
        f = open(f'/tmp/dynarray_ros_domain_{candidate}.lock', 'w')
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            continue
        _domain_lock = f
        return candidate
    raise RuntimeError('no free ROS_DOMAIN_ID in 100..199 for this test session')


DOMAIN_ID = _claim_domain_id()
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ['ROS_DOMAIN_ID'] = str(DOMAIN_ID)
os.environ.pop('ROS_STATIC_PEERS', None)


@pytest.fixture(scope='session')
def ros_env():
    """Environment for ROS processes of this session: loopback discovery, the session's domain id."""
    env = dict(os.environ)
    env.update(ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_DOMAIN_ID=str(DOMAIN_ID),
               PYTHONUNBUFFERED='1', RCUTILS_COLORIZED_OUTPUT='0')
    # what `source install/setup.bash` would add, so a plain `pytest` after colcon build works too
    prefix = ROOT / 'install' / 'dynarray_ros'
    for site in sorted(prefix.glob('lib/python3*/site-packages')):
        paths = env.get('PYTHONPATH', '').split(os.pathsep)
        if str(site) not in paths:
            env['PYTHONPATH'] = os.pathsep.join([str(site)] + [p for p in paths if p])
    if prefix.is_dir() and str(prefix) not in env.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        env['AMENT_PREFIX_PATH'] = os.pathsep.join(
            [str(prefix)] + [p for p in env.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p])
    return env


def installed_exe(name):
    """Path of ``install/dynarray_ros/lib/dynarray_ros/<name>``; skips the test when it is not built."""
    path = INSTALL_LIB / name
    if not (path.is_file() and os.access(path, os.X_OK)):
        pytest.skip(f'{name} is not installed ({path} missing): run colcon build (scripts/setup.sh)')
    return path


@pytest.fixture
def installed():
    """Return the :func:`installed_exe` helper (for test modules that prefer fixtures)."""
    return installed_exe


def format_param(value):
    """``--ros-args -p`` text of a Python value (bools lower-case, lists in YAML flow style)."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(format_param(v) for v in value) + ']'
    if isinstance(value, float):
        return repr(value)
    return str(value)


class NodeProcess:
    """An executable started in its own process group, its output going to ``log_path``."""

    def __init__(self, name, argv, env, log_path):
        self.name = name
        self.argv = argv
        self.log_path = Path(log_path)
        self._log = open(self.log_path, 'wb')
        self.proc = subprocess.Popen(argv, env=env, stdout=self._log, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, start_new_session=True)

    @property
    def pid(self):
        return self.proc.pid

    def running(self):
        return self.proc.poll() is None

    def log(self):
        """Everything the process printed so far."""
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors='replace')

    def wait(self, timeout):
        """Exit code, waiting up to ``timeout`` s (TimeoutExpired if still running)."""
        return self.proc.wait(timeout)

    def stop(self, timeout=5.0):
        """SIGINT (a clean rclpy shutdown), then SIGTERM, then SIGKILL, to this process group only."""
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            if self.proc.poll() is not None:
                break
            try:
                os.killpg(self.proc.pid, sig)
            except ProcessLookupError:
                break
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                continue
        self._log.close()
        return self.proc.returncode


@pytest.fixture
def ros_process(ros_env, tmp_path, request):
    """
    Start installed executables as separate processes: ``start(name, params={}, env={}, args=[])``.

    Parameters go as ``--ros-args -p key:=value``. Every process is stopped at teardown; its log is
    printed (shown by pytest when the test fails).
    """
    started = []

    def start(name, params=None, env=None, args=(), exe=None):
        path = Path(exe) if exe else installed_exe(name)
        argv = [str(path), *args, '--ros-args']
        for key, value in (params or {}).items():
            argv += ['-p', f'{key}:={format_param(value)}']
        full_env = dict(ros_env)
        full_env.update(env or {})
        p = NodeProcess(name, argv, full_env, tmp_path / f'{name}-{len(started)}.log')
        started.append(p)
        return p

    yield start
    for p in started:
        code = p.stop()
        print(f'----- {p.name} (exit {code}): {" ".join(p.argv)}\n{p.log()}')


def call_service(client, request, spin_until, timeout=10.0, attempts=3):
    """
    Call an idempotent service and return its response, re-sending when no response comes in ``timeout`` s.

    A service listed by the graph (``wait_for_service``) may not yet have matched the client's response
    reader, and a request sent then is answered into the void; CI saw a parameter set hang so.
    """
    assert client.wait_for_service(timeout_sec=30.0), f'service {client.srv_name} never appeared'
    for _ in range(attempts):
        future = client.call_async(request)
        if spin_until(future.done, timeout):
            return future.result()
        client.remove_pending_request(future)
    raise AssertionError(f'service {client.srv_name}: no response to {attempts} requests of {timeout} s each')


@pytest.fixture
def ros_node(request):
    """
    Make in-process rclpy nodes, each on a private context: ``node, spin_until = make('name')``.

    ``spin_until(predicate, timeout)`` spins until ``predicate()`` is true (returns True) or the timeout
    (s) passes (returns False).
    """
    rclpy = pytest.importorskip('rclpy')
    from rclpy.executors import SingleThreadedExecutor
    contexts = []

    def make(name):
        ctx = rclpy.context.Context()
        rclpy.init(context=ctx, domain_id=DOMAIN_ID)
        node = rclpy.create_node(name, context=ctx)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        contexts.append((ctx, node, executor))

        def spin_until(predicate, timeout):
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline:
                if predicate():
                    return True
                executor.spin_once(timeout_sec=0.05)
            return bool(predicate())

        return node, spin_until

    yield make
    for ctx, node, executor in contexts:
        executor.shutdown()
        node.destroy_node()
        ctx.try_shutdown()


@pytest.fixture
def pulse_server(tmp_path_factory):
    """
    Start a private PulseAudio daemon with the 8-channel null sink ``dynarray8`` (scripts/pulse.sh).

    Yields a dict of client environment variables (PULSE_SERVER, PULSE_SOURCE=dynarray8.monitor, ...).
    Skips when PulseAudio or pactl/pacat are not installed.
    """
    for tool in ('pulseaudio', 'pactl', 'pacat'):
        if shutil.which(tool) is None:
            pytest.skip(f'{tool} is not installed (apt-get install pulseaudio pulseaudio-utils)')
    # short path: unix socket paths are limited to 108 bytes
    base = Path(f'/tmp/dynarray-pulse-{os.getpid()}-{time.monotonic_ns() % 1000000}')
    proc = subprocess.run(['bash', str(ROOT / 'scripts' / 'pulse.sh'), 'start', str(base)],
                          capture_output=True, text=True, timeout=30)
    if proc.returncode != 0:
        pytest.fail(f'scripts/pulse.sh start failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}')
    env = {}
    for line in proc.stdout.splitlines():
        if line.startswith('export '):
            for item in line[len('export '):].split():
                key, _, value = item.partition('=')
                env[key] = value
    env['DYNARRAY_PULSE_DIR'] = str(base)
    yield env
    subprocess.run(['bash', str(ROOT / 'scripts' / 'pulse.sh'), 'stop', str(base)], capture_output=True,
                   timeout=30)
    shutil.rmtree(base, ignore_errors=True)


def pytest_unconfigure(config):
    """Release the session's domain id claim."""
    global _domain_lock
    if _domain_lock is not None:
        _domain_lock.close()
        _domain_lock = None


@pytest.fixture(scope='module')
def world():
    """Build the default scenario with the robot standing at the first tour stop (both markers in view)."""
    from dynarray_ros.core.array_config import load_array_config
    from dynarray_ros.simulation.simulation_scenario import (default_scenario_file, load_scenario,
                                                             SimulatedWorld)
    cfg = load_array_config(ROOT / 'config' / 'array.yaml')
    sc = load_scenario(default_scenario_file(), cfg)
    w = SimulatedWorld(sc, cfg, run_tour=False)
    stop = sc.tour[0]
    w.robot.x, w.robot.y, w.robot.yaw = float(stop.position[0]), float(stop.position[1]), float(stop.yaw)
    return w
