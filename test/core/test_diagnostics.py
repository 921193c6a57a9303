# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Diagnostics aggregator: rates, latency statistics, condition levels and their expiry."""

import math

import numpy as np
import pytest

from dynarray_ros.core.diagnostics import Diagnostics, ERROR, LatencyStats, OK, RateMeter, WARN


def test_rate_of_periodic_events_over_the_window():
    meter = RateMeter(window_s=5.0)
    period = 2048 / 11025
    t = 0.0
    for _ in range(200):
        meter.tick(t)
        t += period
    # 26 or 27 packets fall in any 5 s window: the rate is right to one event per window
    assert meter.rate(t) == pytest.approx(1 / period, abs=1 / 5.0)
    assert meter.total == 200
    # no events for longer than the window: the rate falls to zero
    assert meter.rate(t + 5.0) == 0.0


def test_a_burst_does_not_read_as_a_huge_rate():
    meter = RateMeter(window_s=5.0)
    for _ in range(8):  # a warm-up backlog published at once
        meter.tick(10.0)
    for k in range(1, 20):
        meter.tick(10.0 + 0.2 * k)
    assert meter.rate(14.0) == pytest.approx(27 / 4.0)
    assert meter.rate(16.0) == pytest.approx(14 / 5.0)  # events at 11.2 .. 13.8 s


def test_latency_median_and_p99():
    stats = LatencyStats(capacity=1000)
    values = np.linspace(0.0, 0.999, 1000)
    for v in np.random.default_rng(1).permutation(values):
        stats.add(float(v))
    stats.add(math.nan)  # ignored
    assert stats.count == 1000
    assert stats.median() == pytest.approx(0.4995)
    assert stats.p99() == pytest.approx(np.percentile(values, 99))
    assert math.isnan(LatencyStats().median())


def test_levels_hold_then_expire_and_values_are_listed():
    d = Diagnostics('dynarray_ros: test', hardware_id='hw', hold_s=10.0)
    assert d.status(0.0).level == OK and d.status(0.0).message == 'ok'
    d.count('dropped packets', 3)
    d.count('dropped packets')
    d.set_value('clock', 'adc')
    d.set_value('clock offset (s)', 0.1234567)
    d.report(WARN, 'overrun', now=1.0)
    d.report(ERROR, 'device lost', now=2.0)
    s = d.status(3.0)
    assert s.level == ERROR and s.message == 'device lost; overrun'
    values = dict(s.values)
    assert values['dropped packets'] == '4' and values['clock'] == 'adc'
    assert values['clock offset (s)'] == '0.123457'
    assert d.status(11.5).level == ERROR       # overrun expired, device lost still held
    assert d.status(12.5).level == OK
    with pytest.raises(ValueError):
        d.report(7, 'bad level', now=0.0)


def test_warning_throttle_logs_once_per_period_and_counts_what_it_held_back():
    from dynarray_ros.core.diagnostics import WarningThrottle
    w = WarningThrottle()
    assert w.admit('nan', 0.0, 5.0) == 0          # first warning of a kind: logged
    assert w.admit('nan', 1.0, 5.0) is None       # within the period: held back
    assert w.admit('nan', 4.9, 5.0) is None
    assert w.admit('gap', 2.0, 5.0) == 0          # kinds are independent
    assert w.admit('nan', 5.0, 5.0) == 2          # logged again, with the two suppressed
    assert w.admit('nan', 5.1, 0.0) == 0          # period 0: every warning is logged
