# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
A stage's settings dataclass (``core.tunables``) as ROS parameters ``<SECTION>.<field>`` of a node.

:func:`declare_settings` declares one parameter per tunable field (range, description, read-only for
start-up fields; the array file's ``tuning`` value as default) and returns a `LiveSettings` whose
``value`` follows accepted runtime changes; :func:`tunable_descriptor` is the descriptor of one field,
for nodes that declare a settings class under their own names.
"""

from typing import Any, Callable

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.node import Node

from dynarray_ros.core.tunables import settings_with, tunables_of, TunableError

# int64 limits: a parameter's integer range must have both ends
_INT64_MIN, _INT64_MAX = -2 ** 63, 2 ** 63 - 1


def tunable_descriptor(meta, default) -> ParameterDescriptor:
    """Build the descriptor of a ``core.tunables.Tunable`` field with ``default``: text, range, read-only."""
    d = ParameterDescriptor(description=meta.describe(), read_only=bool(meta.start_only))
    if meta.lo is None and meta.hi is None or isinstance(default, (bool, str, tuple)):
        return d
    if isinstance(default, int):
        lo = _INT64_MIN if meta.lo is None else int(meta.lo)
        hi = _INT64_MAX if meta.hi is None else int(meta.hi)
        d.integer_range = [IntegerRange(from_value=lo, to_value=hi, step=1)]
    else:
        lo = -float('inf') if meta.lo is None else float(meta.lo)
        hi = float('inf') if meta.hi is None else float(meta.hi)
        d.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi)]
    return d


class LiveSettings:
    """
    The current instance of one settings dataclass declared as node parameters.

    ``value`` is replaced (never mutated) when a runtime parameter set is accepted, so a reader that takes
    ``value`` once per unit of work sees one consistent set of settings. ``section`` is the parameter
    prefix; ``parameters`` maps each parameter name to its field. ``on_change(settings)`` callbacks run
    after each accepted change.
    """

    def __init__(self, section: str, value, parameters: dict):
        self.section = section
        self.value = value
        self.parameters = dict(parameters)
        self._callbacks = []

    def on_change(self, callback: Callable[[Any], None]):
        """Call ``callback(new_settings)`` after every accepted runtime change."""
        self._callbacks.append(callback)

    def changes_of(self, params) -> dict:
        """Field -> value of the ``rclpy.Parameter`` s in ``params`` that belong to these settings."""
        return {self.parameters[p.name]: plain_value(p.value) for p in params if p.name in self.parameters}

    def validate(self, params) -> SetParametersResult:
        """Judge a parameter set (on-set callback): refused with the ``TunableError`` text if bad."""
        try:
            settings_with(self.value, self.changes_of(params), self.section)
        except TunableError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def apply(self, params):
        """Post-set: take the accepted values and notify the callbacks."""
        changes = self.changes_of(params)
        if not changes:
            return
        self.value = settings_with(self.value, changes, self.section)
        for cb in self._callbacks:
            cb(self.value)


def declare_settings(node: Node, settings_cls, array_config, on_change=None) -> LiveSettings:
    """
    Declare ``<SECTION>.<field>`` for every tunable field of ``settings_cls`` and return its `LiveSettings`.

    Defaults are the array file's values (``array_config.settings(settings_cls)``); descriptions come from
    ``Tunable.describe()``; numbers get their range; ``start_only`` fields are read-only. The values given
    at start-up are validated with ``core.tunables``: a bad one raises ``TunableError`` naming the
    parameter (``node_runner.run_node`` turns it into a refusal, exit status 2). A runtime set of a
    changeable field is refused with the reason when invalid, else ``value`` is replaced and ``on_change``
    (optional) is called with the new settings.
    """
    section = settings_cls.SECTION
    base = array_config.settings(settings_cls)
    parameters = {}
    for name, _, meta in tunables_of(settings_cls):
        default = getattr(base, name)
        param = f'{section}.{name}'
        ros_default = list(default) if isinstance(default, tuple) else default
        node.declare_parameter(param, ros_default, tunable_descriptor(meta, default))
        parameters[param] = name
    given = {field: plain_value(node.get_parameter(p).value) for p, field in parameters.items()}
    live = LiveSettings(section, settings_with(base, given, section), parameters)
    if on_change is not None:
        live.on_change(on_change)
    node.add_on_set_parameters_callback(live.validate)
    node.add_post_set_parameters_callback(live.apply)
    return live


def plain_value(value):
    """Return a parameter value as ``core.tunables`` takes it (arrays as tuples of float)."""
    if isinstance(value, (list, tuple)) or hasattr(value, 'tolist'):
        return tuple(float(v) for v in value)
    return value
