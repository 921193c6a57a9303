# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Figure 3's analysis: the closed form, the paper's worked numbers, and the check through the core."""

import math

import numpy as np
import pytest

from dynarray_ros.evaluation import error_analysis as ea

FIVE = math.radians(5.0)


@pytest.mark.parametrize('theta_deg', [2.0, 10.0, 30.0, 45.0, 60.0, 75.0, 84.0, 86.0, 90.0])
@pytest.mark.parametrize('d', [0.3, 1.0, 2.5])
def test_max_error_is_where_the_angle_error_reaches_the_allowed_value(theta_deg, d):
    th = math.radians(theta_deg)
    e = float(ea.max_position_error(th, d))
    assert 0.0 < e < d
    # one sign of the error reaches exactly 5 deg there, and no error of either sign below it does
    worst = max(float(ea.angle_error(th, d, e)), float(ea.angle_error(th, d, -e)))
    assert worst == pytest.approx(FIVE, abs=1e-9)
    for frac in (0.2, 0.5, 0.9, 0.99):
        for sign in (1, -1):
            assert float(ea.angle_error(th, d, sign * frac * e)) < FIVE


def test_paper_worked_numbers():
    # introduction: 0.3 m apart, 1 cm error -> "a 14-deg error" (on the array axis)
    assert math.degrees(float(ea.angle_error(math.pi / 2, 0.3, 0.01))) == pytest.approx(14.6, abs=0.1)
    # section III.B.1: on the axis less than 1 cm matters; a 2 m pair tolerates 7.6 mm for 5 deg
    assert float(ea.max_position_error(math.pi / 2, 2.0)) == pytest.approx(2.0 * (1 / math.cos(FIVE) - 1))
    assert float(ea.max_position_error(math.pi / 2, 2.0)) < 0.01
    # broadside and small angles: errors much larger than the visual system's ~1 cm are acceptable
    assert float(ea.max_position_error(math.radians(15), 0.3)) > 0.05


def test_tolerance_scales_with_baseline_and_shrinks_towards_the_axis():
    th = np.radians(np.arange(6.0, 81.0, 1.0))
    e1 = ea.max_position_error(th, 1.0)
    assert np.all(np.diff(e1) < 0)
    np.testing.assert_allclose(ea.max_position_error(th, 2.5), 2.5 * e1, rtol=1e-12)
    with pytest.raises(ValueError, match='baseline'):
        ea.max_position_error(0.3, 0.0)
    with pytest.raises(ValueError, match='theta'):
        ea.max_position_error(2.0, 1.0)


@pytest.mark.slow
@pytest.mark.parametrize('theta_deg, d', [(30.0, 0.3), (60.0, 1.0), (90.0, 2.0)])
def test_simulated_pipeline_agrees_with_the_closed_form(theta_deg, d):
    th = math.radians(theta_deg)
    closed = float(ea.max_position_error(th, d))
    sim = ea.simulated_max_error(th, d, seed=int(theta_deg))
    # GCC-PHAT of one 2048-sample packet at 30 dB SNR measures the delay to a few hundredths of a sample
    assert sim == pytest.approx(closed, rel=0.15)


def test_simulated_angle_error_follows_the_prediction():
    th = math.radians(40.0)
    for e in (-0.02, 0.02, 0.05):
        measured, predicted = ea.simulated_angle_error(th, 0.5, e, seed=3)
        assert measured == pytest.approx(predicted, abs=math.radians(0.3))
    # no position error: the angle comes out right
    measured, predicted = ea.simulated_angle_error(th, 0.5, 0.0, seed=3)
    assert predicted < 1e-12 and measured < math.radians(0.3)


def test_figure3_writes_a_png(tmp_path):
    out = tmp_path / 'f3.png'
    ea.figure3(out, simulated=[{'theta_deg': 30.0, 'baseline_m': 0.3, 'simulated_max_error_m': 0.039}])
    assert out.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
