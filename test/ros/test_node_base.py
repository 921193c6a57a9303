# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""node_base: settings dataclasses as ROS parameters (in-process rclpy), worker stop, warning throttle."""

from dataclasses import dataclass, replace
import threading
import time
from typing import ClassVar, Tuple

import pytest

pytest.importorskip('rclpy')

import rclpy  # noqa: E402
from rclpy.exceptions import ParameterException  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from dynarray_ros.core.array_config import load_array_config  # noqa: E402
from dynarray_ros.core.diagnostics import ERROR  # noqa: E402
from dynarray_ros.core.tunables import tunable, TunableError  # noqa: E402
from dynarray_ros.ros.node_base import declare_parameters, NodeBase, ParameterSpec  # noqa: E402
from dynarray_ros.ros.settings_parameters import declare_settings  # noqa: E402

pytestmark = pytest.mark.ros


@dataclass(frozen=True)
class SmallSettings:
    """A settings class with one field of every kind the parameters support."""

    SECTION: ClassVar[str] = 'likelihood'
    gain: float = tunable(1.0, 'a gain', 'dB', lo=0.0, hi=10.0, start_only=False)
    taps: int = tunable(4, 'filter taps', lo=1, hi=64)
    enabled: bool = tunable(True, 'switch', start_only=False)
    mode: str = tunable('fast', 'how', choices=('fast', 'slow'), start_only=False)
    band: Tuple[float, float] = tunable((100.0, 4000.0), 'band', 'Hz', lo=0.0, hi=20000.0)

    def __post_init__(self):
        if self.band[0] >= self.band[1]:
            raise ValueError(f'band: low edge {self.band[0]} must be below the high edge {self.band[1]}')


@pytest.fixture(scope='module')
def ros():
    rclpy.init()
    yield
    rclpy.shutdown()


@pytest.fixture
def config():
    cfg = load_array_config()
    return replace(cfg, tuning={'likelihood': {'gain': 2.5, 'band': [200.0, 3000.0]}})


def _node(name, overrides=()):
    return NodeBase(name, parameter_overrides=[Parameter(k, value=v) for k, v in overrides])


def test_defaults_come_from_the_array_file_with_descriptors(ros, config):
    node = _node('settings_defaults')
    try:
        live = declare_settings(node, SmallSettings, config)
        assert live.value == SmallSettings(gain=2.5, band=(200.0, 3000.0))
        assert node.get_parameter('likelihood.gain').value == 2.5
        assert list(node.get_parameter('likelihood.band').value) == [200.0, 3000.0]
        d = node.describe_parameter('likelihood.gain')
        assert d.description == 'a gain [dB] range 0 .. 10' and not d.read_only
        assert (d.floating_point_range[0].from_value, d.floating_point_range[0].to_value) == (0.0, 10.0)
        d = node.describe_parameter('likelihood.taps')
        assert d.read_only and (d.integer_range[0].from_value, d.integer_range[0].to_value) == (1, 64)
        assert node.describe_parameter('likelihood.mode').description == 'how one of fast, slow'
    finally:
        node.destroy_node()


def test_start_up_values_are_validated_naming_the_parameter(ros, config):
    node = _node('settings_overrides', [('likelihood.gain', 3.0), ('likelihood.mode', 'slow')])
    try:
        assert declare_settings(node, SmallSettings, config).value.mode == 'slow'
    finally:
        node.destroy_node()
    for key, value, match in (('likelihood.mode', 'medium', 'likelihood.mode: must be one of'),
                              ('likelihood.band', [3000.0, 200.0], 'likelihood: band: low edge'),
                              ('likelihood.band', [1.0, 2.0, 3.0], 'likelihood.band: must be a list of 2')):
        node = _node('settings_bad', [(key, value)])
        try:
            with pytest.raises(TunableError, match=match):
                declare_settings(node, SmallSettings, config)
        finally:
            node.destroy_node()
    node = _node('settings_range', [('likelihood.gain', 11.0)])
    try:  # outside the descriptor's range: rclpy refuses it itself, naming the parameter
        with pytest.raises(ParameterException, match='likelihood.gain'):
            declare_settings(node, SmallSettings, config)
    finally:
        node.destroy_node()


def test_runtime_sets_update_the_settings_or_are_refused_with_the_reason(ros, config):
    node = _node('settings_runtime')
    seen = []
    try:
        live = declare_settings(node, SmallSettings, config, on_change=seen.append)
        ok = node.set_parameters([Parameter('likelihood.gain', value=4.0)])[0]
        assert ok.successful and live.value.gain == 4.0 and seen[-1] is live.value
        bad = node.set_parameters([Parameter('likelihood.mode', value='medium')])[0]
        assert not bad.successful and 'likelihood.mode: must be one of fast, slow' in bad.reason
        assert live.value.mode == 'fast' and node.get_parameter('likelihood.mode').value == 'fast'
        frozen = node.set_parameters([Parameter('likelihood.taps', value=8)])[0]
        assert not frozen.successful and live.value.taps == 4  # start_only: read-only
        assert len(seen) == 1
    finally:
        node.destroy_node()


def test_parameter_table_and_worker_stop(ros):
    node = _node('table_and_worker')
    try:
        declare_parameters(node, [ParameterSpec('queue_size', 10, 'queue', 1, 100),
                                  ParameterSpec('period', 0.5, 'period', 0.0, 1.0, read_only=True),
                                  ParameterSpec('warning_period', 3600.0, 'throttle')])
        assert node.describe_parameter('queue_size').integer_range[0].to_value == 100
        assert node.describe_parameter('period').read_only
        started = threading.Event()

        def work():
            with node._cv:
                started.set()
                while node.running:
                    node._cv.wait(10.0)

        node.start_worker(work, 'test_worker')
        assert started.wait(5.0)
        node._warn('bad input', 'first')
        node._warn('bad input', 'second (held back)')
        assert node.diag.counters['bad input'] == 2
    finally:
        node.destroy_node()
    assert not node.running and not node._worker.is_alive()


def test_a_failing_unit_of_work_is_counted_reported_and_does_not_raise(ros):
    node = _node('guarded_work')
    try:
        done = []
        assert node.run_guarded(done.append, 'packet', 1) and done == [1]
        assert not node.run_guarded(lambda: 1 / 0, 'packet')
        assert node.diag.counters['processing errors'] == 1
        assert node.diag.level(time.monotonic()) == ERROR
    finally:
        node.destroy_node()


def test_a_parameter_with_choices_is_refused_outside_them(ros):
    spec = [ParameterSpec('mode', 'fast', 'how', choices=('fast', 'slow'))]
    node = _node('choices_start', [('mode', 'bogus')])
    try:
        with pytest.raises(ValueError, match="parameter mode: 'bogus' is not one of fast, slow"):
            declare_parameters(node, spec)
    finally:
        node.destroy_node()
    node = _node('choices_runtime')
    try:
        declare_parameters(node, spec)
        result = node.set_parameters([Parameter('mode', value='medium')])[0]
        assert not result.successful and result.reason == "mode must be one of fast, slow, got 'medium'"
        assert node.set_parameters([Parameter('mode', value='slow')])[0].successful
        assert node.param('mode') == 'slow'
    finally:
        node.destroy_node()
