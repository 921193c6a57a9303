# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Log-odds arithmetic of the auditory evidence grid and its inverse sensor model."""

import math

import numpy as np
import pytest

from dynarray_ros.acoustics.evidence_grid import EvidenceGrid, logit
from dynarray_ros.core.spatial_grid import GridSpec

GRID = GridSpec([0.0, 0.0, 0.0], [1.0, 1.0, 0.5], 0.1)


def _measurement(rng, peak_cell=7):
    f = rng.normal(0.0, 0.05, GRID.n_cells)
    f[peak_cell] = 1.0
    return f


def test_inverse_sensor_model_range_and_background():
    rng = np.random.default_rng(1)
    f = _measurement(rng)
    ev = EvidenceGrid(GRID)
    p = ev.measurement_probability(f)
    assert p.min() == pytest.approx(0.01) and p.max() == pytest.approx(0.99)
    assert p[7] == pytest.approx(0.99)
    assert p[np.argmin(f)] == pytest.approx(0.01)
    # the typical (median) cell is uninformative
    assert abs(float(np.median(p)) - 0.5) < 0.02
    # monotone in the measurement
    order = np.argsort(f)
    assert np.all(np.diff(p[order]) >= -1e-7)


def test_update_keeps_the_statistics_of_its_measurement():
    rng = np.random.default_rng(5)
    f = _measurement(rng).astype(np.float32)
    ev = EvidenceGrid(GRID)
    assert all(math.isnan(v) for v in ev.last_statistics)
    assert ev.update(f)
    f_max, f_min, background = ev.last_statistics
    assert (f_max, f_min) == (float(f.max()), float(f.min()))
    assert background == float(np.median(f[ev.background_cells]))
    minmax = EvidenceGrid(GRID, scaling='minmax')
    minmax.update(f)
    assert minmax.last_statistics[:2] == (f_max, f_min) and math.isnan(minmax.last_statistics[2])


def test_two_updates_add_in_log_odds():
    rng = np.random.default_rng(2)
    f1, f2 = _measurement(rng), _measurement(rng, peak_cell=20)
    ev = EvidenceGrid(GRID)
    ev.update(f1)
    l1 = ev.log_odds.copy()
    np.testing.assert_allclose(l1, logit(ev.measurement_probability(f1).astype(float)), rtol=1e-6, atol=1e-6)
    assert l1[7] == pytest.approx(math.log(0.99 / 0.01), rel=1e-6)
    ev.update(f2)
    expected = l1 + logit(ev.measurement_probability(f2).astype(float))
    np.testing.assert_allclose(ev.log_odds, expected, rtol=1e-6, atol=1e-6)
    assert ev.n_updates == 2
    # probability of a cell that was best twice: 0.99^2 / (0.99^2 + 0.01^2)
    ev.reset()
    ev.update(f1)
    ev.update(f1)
    assert ev.probability()[7] == pytest.approx(0.99 ** 2 / (0.99 ** 2 + 0.01 ** 2), rel=1e-6)


def test_custom_clamp_and_reset():
    rng = np.random.default_rng(3)
    ev = EvidenceGrid(GRID, p_min=0.2, p_max=0.7)
    ev.update(_measurement(rng))
    assert ev.log_odds.max() == pytest.approx(logit(0.7), rel=1e-6)
    assert ev.log_odds.min() == pytest.approx(logit(0.2), rel=1e-6)
    ev.reset()
    assert np.all(ev.log_odds == 0.0) and ev.n_updates == 0
    np.testing.assert_allclose(ev.probability(), 0.5)


def test_flat_measurement_adds_nothing():
    ev = EvidenceGrid(GRID)
    assert ev.update(np.full(GRID.n_cells, 0.3)) is False
    assert np.all(ev.log_odds == 0.0)
    assert ev.n_flat == 1 and ev.n_updates == 1


def test_forgetting_halves_after_half_life():
    rng = np.random.default_rng(4)
    steps = 10
    forgetting = 1.0 - 0.5 ** (1.0 / steps)
    ev = EvidenceGrid(GRID, forgetting=forgetting)
    ev.update(_measurement(rng))
    start = ev.log_odds.copy()
    assert ev.half_life_updates() == pytest.approx(steps)
    for _ in range(steps):
        ev.update(np.zeros(GRID.n_cells))               # flat: only the decay acts
    np.testing.assert_allclose(ev.log_odds, 0.5 * start, rtol=1e-9)
    assert EvidenceGrid(GRID).half_life_updates() == math.inf


def test_state_round_trip(tmp_path):
    rng = np.random.default_rng(5)
    ev = EvidenceGrid(GRID, forgetting=0.1)
    ev.update(_measurement(rng))
    ev.update(_measurement(rng, 3))
    path = tmp_path / 'evidence.npz'
    np.savez(path, **ev.to_state())
    back = EvidenceGrid.from_state(dict(np.load(path)), grid=GRID)
    np.testing.assert_array_equal(back.log_odds, ev.log_odds)
    assert back.n_updates == 2 and back.forgetting == 0.1 and back.grid == GRID
    with pytest.raises(ValueError, match='differs'):
        EvidenceGrid.from_state(ev.to_state(), grid=GridSpec([0, 0, 0], [1, 1, 1], 0.1))
    bad = ev.to_state()
    del bad['log_odds']
    with pytest.raises(ValueError, match='log_odds'):
        EvidenceGrid.from_state(bad)


def test_rejects_bad_measurements_and_parameters():
    ev = EvidenceGrid(GRID)
    f = np.zeros(GRID.n_cells)
    f[3] = np.nan
    with pytest.raises(ValueError, match='NaN'):
        ev.update(f)
    with pytest.raises(ValueError, match='shape'):
        ev.update(np.zeros(5))
    with pytest.raises(ValueError, match='p_min'):
        EvidenceGrid(GRID, p_min=0.6)
    with pytest.raises(ValueError, match='forgetting'):
        EvidenceGrid(GRID, forgetting=1.0)


def test_minmax_scaling_is_the_papers_linear_map():
    rng = np.random.default_rng(6)
    f = _measurement(rng)
    p = EvidenceGrid(GRID, scaling='minmax').measurement_probability(f)
    expected = 0.01 + 0.98 * (f - f.min()) / (f.max() - f.min())
    np.testing.assert_allclose(p, expected, atol=1e-6)
    with pytest.raises(ValueError, match='scaling'):
        EvidenceGrid(GRID, scaling='rank')


class _Offset:
    """A deferred addition of one value to every cell (what ``EvidenceGrid.defer`` is given)."""

    def __init__(self, value):
        self.value, self.applied = value, 0

    def apply(self, log_odds):
        if self.value:
            log_odds += self.value
            self.applied += 1
        self.value = 0.0

    def discard(self):
        self.value = 0.0

    def scale(self, factor):
        self.value *= factor


def test_deferred_addition_is_applied_when_read_scaled_by_forgetting_and_dropped_by_reset():
    grid = GridSpec([0.0, 0.0, 0.0], [1.0, 1.0, 0.0], 0.5)
    ev = EvidenceGrid(grid, forgetting=0.5)
    add = _Offset(2.0)
    ev.defer(add)
    assert not ev.stored_log_odds.any()           # nothing added yet
    assert ev.begin_update((0.0, 1.0, 1.0))       # forgetting halves the deferred value too
    np.testing.assert_array_equal(ev.log_odds, 1.0)
    assert add.applied == 1 and add.value == 0.0
    add.value = 3.0
    ev.reset()
    assert not ev.log_odds.any() and add.applied == 1
    other = _Offset(1.0)
    add.value = 4.0
    ev.defer(other)                               # the previous addition is applied first
    np.testing.assert_array_equal(ev.stored_log_odds, 4.0)
    ev.release(other)
    np.testing.assert_array_equal(ev.log_odds, 5.0)
    ev.release(other)                             # no longer registered: nothing twice
    np.testing.assert_array_equal(ev.log_odds, 5.0)


def _numpy_increment(f, model, p_min, p_max):
    """The sensor model's log-odds (float32) in plain numpy operations, one per pass."""
    b, lo, hi = model
    two = np.float32(2.0)
    d = np.subtract(f, np.float32(b), dtype=np.float32)
    other = d * (np.float32(lo) * two)
    d = d * (np.float32(hi) * two)
    x = (np.maximum if hi >= lo else np.minimum)(d, other)
    x = np.clip(x, np.float32(p_min - 0.5) * two, np.float32(p_max - 0.5) * two)
    return np.arctanh(x) * two


@pytest.mark.parametrize('dtype', [np.float32, np.float64])
@pytest.mark.parametrize('scaling', ['median', 'minmax'])
def test_update_has_the_bits_of_the_numpy_passes(dtype, scaling):
    """The compiled sensor map and log-odds sum give numpy's float32 operations' bits, both slope orders."""
    rng = np.random.default_rng(9)
    ev = EvidenceGrid(GRID, scaling=scaling)
    expected = np.zeros(GRID.n_cells)
    for skew in (3.0, 0.2, 1.0):                  # hi > lo, hi < lo, and ties at the background itself
        f = (rng.gamma(skew, size=GRID.n_cells) - rng.random()).astype(dtype)
        f[:50] = np.median(f)
        model = ev.sensor_model(float(f.max()), float(f.min()), ev._background(f))
        increment = _numpy_increment(f, model, ev.p_min, ev.p_max)
        assert ev.log_odds_increment(f, model).tobytes() == increment.tobytes()
        expected = expected + increment
        assert ev.update(f)
        assert ev.log_odds.tobytes() == expected.tobytes()


def test_sensor_map_refuses_mismatched_buffers():
    from dynarray_ros.acoustics import evidence_loops
    f = np.zeros(10, dtype=np.float32)
    with pytest.raises(ValueError, match='entries'):
        evidence_loops.sensor_map(f, 0.0, 1.0, 1.0, -0.5, 0.5, True, np.empty(9, dtype=np.float32))
    with pytest.raises(TypeError, match='float32'):
        evidence_loops.sensor_map(f, 0.0, 1.0, 1.0, -0.5, 0.5, True, np.empty(10))
    with pytest.raises(TypeError, match='float32 or float64'):
        evidence_loops.sensor_map(f.astype(np.int32), 0.0, 1.0, 1.0, -0.5, 0.5, True, np.empty(10, 'f4'))
    with pytest.raises(TypeError, match='float64'):
        evidence_loops.add_doubled(np.zeros(10, dtype=np.float32), f)
    with pytest.raises(ValueError, match='entries'):
        evidence_loops.add_doubled(np.zeros(11), f)


def test_a_strided_measurement_is_mapped_like_a_contiguous_one():
    f = np.random.default_rng(10).normal(size=2 * GRID.n_cells)
    strided, dense = EvidenceGrid(GRID), EvidenceGrid(GRID)
    assert strided.update(f[::2]) and dense.update(f[::2].copy())
    assert strided.log_odds.tobytes() == dense.log_odds.tobytes()
