# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
What every long-running node shares: worker thread, diagnostics timer, warnings, parameter declaration.

`NodeBase` is an ``rclpy`` ``Node`` subclass; a node derives from it instead of ``Node`` and

- calls :meth:`NodeBase.start_diagnostics` once (a wall-clock timer publishes ``/diagnostics``; override
  :meth:`NodeBase.update_diagnostics` to set values just before each status is taken);
- calls :meth:`NodeBase.start_worker` with the function its worker thread runs; that function loops while
  :attr:`NodeBase.running` and waits on the condition ``self._cv`` (shared with the callbacks that feed
  it), which :meth:`NodeBase.stop_worker` (called by ``destroy_node``) notifies; the worker runs each unit
  of work through :meth:`NodeBase.run_guarded`, so a failing one is counted, reported and logged instead
  of ending the thread;
- reports a bad input with ``self._warn(key, message)``: counted under ``key`` in the diagnostics, status
  raised to WARN, logged at most once per ``warning_period`` parameter (if the node declares one, else
  `DEFAULT_WARNING_PERIOD`) with the number held back;
- may set ``self.stall`` to a `core.stall_watch.StallWatch` it feeds: every status then checks it against
  the ``stall_timeout`` parameter and raises the status to ERROR with the reason
  (:meth:`NodeBase.stall_detail` adds what the node waits for);
- reports the bytes its queues hold (:meth:`NodeBase.held_bytes`, value ``queue bytes``) and gives freed
  memory back to the system once they drained after a burst (`core.memory_release`);
- warns (``duplicate node name``, status WARN, value ``nodes with this name``) while another node with its
  fully qualified name is in the graph, checked every `NAME_CHECK_PERIOD` s.

:func:`declare_parameters` declares a node's own parameters from a table of `ParameterSpec` (a string
parameter with ``choices`` is refused at start-up and at runtime when its value is not one of them).
The tunables of the core stages are declared from their settings dataclasses by
`ros.settings_parameters`.
"""

from dataclasses import dataclass
import threading
import time
from typing import Any, Callable, Iterable, Optional, Tuple

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from dynarray_ros.core.diagnostics import Diagnostics, ERROR, WARN, WarningThrottle
from dynarray_ros.core.memory_release import BurstRelease
from dynarray_ros.core.stall_watch import DEFAULT_STALL_TIMEOUT_S
from dynarray_ros.ros.codecs.diagnostics import diagnostic_array
from dynarray_ros.ros.node_runner import describe

#: wall seconds between two log lines of one warning kind when the node has no ``warning_period``
DEFAULT_WARNING_PERIOD = 5.0
#: wall seconds ``stop_worker`` waits for the worker thread to finish
WORKER_JOIN_TIMEOUT = 5.0
#: wall seconds between two log lines of a failing unit of work (a bug repeats with every input)
FAILURE_LOG_PERIOD = 5.0
#: wall seconds between two looks for another node with this node's name (a graph query is cheap)
NAME_CHECK_PERIOD = 2.0


class NodeBase(Node):
    """
    A ``Node`` with a worker thread, a ``/diagnostics`` timer and a warning throttle (module docstring).

    Parameters
    ----------
    node_name : str
        The node's default name.
    diagnostics_name : str, optional
        Name of the node's diagnostic status; default ``"dynarray_ros: <node name>"``.
    **kwargs
        Passed to ``rclpy.node.Node``.

    """

    def __init__(self, node_name: str, diagnostics_name: Optional[str] = None, **kwargs):
        super().__init__(node_name, **kwargs)
        self.diag = Diagnostics(diagnostics_name or f'dynarray_ros: {self.get_name()}',
                                hardware_id=self.get_fully_qualified_name())
        self._cv = threading.Condition()
        self._running = True
        self._worker = None
        self._warnings = WarningThrottle()
        self.pub_diag = None
        self.stall = None  # a StallWatch the node feeds, checked with every status
        self._stall_message = ''
        self._release = BurstRelease()

    @property
    def running(self) -> bool:
        """False once the node is being stopped (the worker's loop condition)."""
        return self._running

    def is_running(self) -> bool:
        """Return `running` (a method, for code that polls it, e.g. a queue's wait)."""
        return self._running

    def param(self, name: str):
        """Return the current value of parameter ``name`` (runtime changes are seen at the next call)."""
        return self.get_parameter(name).value

    # ----------------------------------------------------------------- diagnostics
    def start_diagnostics(self, period_s: float, wall_clock: bool = True):
        """Publish ``/diagnostics`` every ``period_s`` s (steady wall time, or the node clock)."""
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(NAME_CHECK_PERIOD, self.check_duplicate_name, clock=steady)
        return self.create_timer(float(period_s), self.publish_diagnostics,
                                 clock=steady if wall_clock else None)

    def update_diagnostics(self, now: float):
        """Set values that are sampled, not counted, before a status is taken (``now``: monotonic s)."""

    def note_burst(self, nbytes: int):
        """Note a message of ``nbytes`` refused unheld: its memory is given back with the next status."""
        self._release.spike(nbytes)

    def held_bytes(self) -> int:
        """Bytes of input the node's queues hold now (0 when it has none)."""
        return 0

    def stall_detail(self) -> str:
        """Say what the node's input waits for, for a stall message ('' when nothing in particular)."""
        return ''

    def publish_diagnostics(self):
        """Publish the node's status now (the timer's callback)."""
        now = time.monotonic()
        self.update_diagnostics(now)
        held = self.held_bytes()
        self.diag.set_value('queue bytes', held)
        if self._release.update(held) is not None:
            self.diag.set_value('memory releases', self._release.n_releases)
        if self.stall is not None:
            timeout = (float(self.param('stall_timeout')) if self.has_parameter('stall_timeout')
                       else DEFAULT_STALL_TIMEOUT_S)
            self._check_stall(now, timeout)
        self.pub_diag.publish(diagnostic_array([self.diag.status(now)], self.get_clock().now().to_msg()))

    def _check_stall(self, now: float, timeout: float):
        stalled = self.stall.check(now, timeout, self.stall_detail())
        self.diag.set_value('stalls', self.stall.n_stalls)
        self.diag.set_value('input waiting unused', self.stall.amount(now) or 'none')
        if self._stall_message and stalled != self._stall_message:
            self.diag.clear(self._stall_message)  # ended, or what it waits for changed
        if stalled:
            self.diag.report(ERROR, stalled, now)
            self.get_logger().error(f'{stalled} ({self.stall.amount(now)})',
                                    throttle_duration_sec=DEFAULT_WARNING_PERIOD)
        self._stall_message = stalled or ''

    def check_duplicate_name(self):
        """Warn while another node with this node's fully qualified name is in the graph (a timer)."""
        me = (self.get_name(), self.get_namespace())
        n = sum(1 for entry in self.get_node_names_and_namespaces() if tuple(entry) == me)
        self.diag.set_value('nodes with this name', n)
        if n > 1:
            self._warn('duplicate node name', f'{n} nodes named {self.get_fully_qualified_name()} are in the '
                       'graph: their outputs mix and their parameters and services are ambiguous; give each '
                       'its own name or namespace')

    def _warn(self, key: str, message: str, n: int = 1):
        """Add ``n`` to counter ``key``, set the status to WARN, log ``message`` (once a warning period)."""
        now = time.monotonic()
        self.diag.count(key, n)
        self.diag.report(WARN, key, now)
        period = (float(self.get_parameter('warning_period').value) if self.has_parameter('warning_period')
                  else DEFAULT_WARNING_PERIOD)
        suppressed = self._warnings.admit(key, now, period)
        if suppressed is not None:
            more = f' ({suppressed} more since the last report)' if suppressed else ''
            self.get_logger().warning(message + more)

    # ----------------------------------------------------------------- worker thread
    def start_worker(self, target: Callable[[], None], name: str):
        """Start the worker thread running ``target`` (a daemon, so a hung worker cannot block exit)."""
        self._worker = threading.Thread(target=target, name=name, daemon=True)
        self._worker.start()

    def run_guarded(self, work: Callable[..., None], what: str, *args) -> bool:
        """
        Run ``work(*args)`` on the worker thread; return False when it raised.

        A bug must not kill the worker: the exception is counted ('processing errors'), raises the status to
        ERROR and is logged as ``"<what> processing failed: <type>: <text>"`` at most every
        `FAILURE_LOG_PERIOD` s.
        """
        try:
            work(*args)
        except Exception as exc:  # noqa: BLE001 - a bug must not kill the worker; say it loudly
            self.diag.count('processing errors')
            self.diag.report(ERROR, 'processing error', time.monotonic())
            self.get_logger().error(f'{what} processing failed: {type(exc).__name__}: {exc}',
                                    throttle_duration_sec=FAILURE_LOG_PERIOD)
            return False
        return True

    def stop_worker(self, timeout_s: float = WORKER_JOIN_TIMEOUT):
        """Clear `running`, wake every waiter on ``self._cv`` and join the worker (idempotent)."""
        with self._cv:
            self._running = False
            self._cv.notify_all()
        if self._worker is not None and self._worker is not threading.current_thread():
            self._worker.join(timeout=timeout_s)

    def destroy_node(self):
        """Stop the worker thread, then destroy the node."""
        self.stop_worker()
        return super().destroy_node()


# --------------------------------------------------------------------------------------------- parameters

@dataclass(frozen=True)
class ParameterSpec:
    """One row of a node's parameter table: name, default, description, [lo, hi], read-only, choices."""

    name: str
    default: Any
    text: str
    lo: Optional[float] = None
    hi: Optional[float] = None
    read_only: bool = False
    choices: Tuple[str, ...] = ()


#: the parameter every node that reads the array description declares
ARRAY_FILE = ParameterSpec('array_file', '', 'Array description YAML; empty: the installed '
                           'config/array.yaml.', read_only=True)

#: the parameter of both ends of ``cmd_vel`` (the node that drives, the robot that obeys)
CMD_VEL_STAMPED = ParameterSpec('cmd_vel_stamped', True, '`cmd_vel` is geometry_msgs/TwistStamped (as '
                                'Jazzy\'s diff_drive_controller expects); false: geometry_msgs/Twist.',
                                read_only=True)


def declare_parameters(node: Node, specs: Iterable[ParameterSpec]):
    """
    Declare every parameter of ``specs`` on ``node`` (integer ranges for integer defaults).

    A parameter with ``choices`` given a value outside them raises ``ValueError`` here; a runtime set of
    such a value is refused with the reason (`ChoiceCheck`).
    """
    specs = list(specs)
    for s in specs:
        integer = isinstance(s.default, int) and not isinstance(s.default, bool)
        node.declare_parameter(s.name, s.default, describe(s.text, s.lo, s.hi, integer=integer,
                                                           read_only=s.read_only))
    check = ChoiceCheck({s.name: s.choices for s in specs if s.choices})
    if check.choices:
        check.check_start(node)
        node.add_on_set_parameters_callback(check)


class ChoiceCheck:
    """The on-set callback of the parameters that take one of a few values: name -> allowed values."""

    def __init__(self, choices: dict):
        self.choices = dict(choices)

    def check_start(self, node: Node):
        """Raise ``ValueError`` when a parameter's value at start-up is not one of its choices."""
        for name, allowed in self.choices.items():
            value = node.get_parameter(name).value
            if value not in allowed:
                raise ValueError(f'parameter {name}: {value!r} is not one of {", ".join(allowed)}')

    def __call__(self, params) -> SetParametersResult:
        """Refuse a parameter set giving one of these parameters a value outside its choices."""
        for prm in params:
            allowed = self.choices.get(prm.name)
            if allowed is not None and prm.value not in allowed:
                return SetParametersResult(successful=False, reason=f'{prm.name} must be one of '
                                           f'{", ".join(allowed)}, got {prm.value!r}')
        return SetParametersResult(successful=True)
