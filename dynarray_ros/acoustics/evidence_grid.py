# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Auditory evidence grid: a world-fixed log-odds grid fusing spatial likelihoods over time and poses.

Inverse sensor model.  Each measurement (a spatial likelihood, one value per cell) is mapped to a
probability ``p`` in ``[p_min, p_max]`` (the paper's [0.01, 0.99]) relative to the measurement's own
statistics: the background level ``b`` is the median of the likelihood (over a fixed, regular
sample of at most 8192 cells, so it costs O(1) per packet), and

    p = 0.5 + (p_max - 0.5) * (F - b) / (F_max - b)    for F >= b,
    p = 0.5 - (0.5 - p_min) * (b - F) / (b - F_min)    for F <  b.

So the best cell of a measurement gets ``p_max``, the worst ``p_min`` and the typical (background)
cell 0.5, which adds nothing: a flat measurement (``F_max - F_min`` below ``flat_tolerance``)
changes no cell and is counted in ``n_flat``.  Each cell's log-odds ``log(p / (1 - p))`` is added to
the grid (prior 0.5, log-odds 0), so measurements multiply as independent evidence.

Forgetting (for moving sources): before each update the log-odds are multiplied by
``1 - forgetting``, so old evidence halves after ``log(0.5) / log(1 - forgetting)`` updates.
"""

from dataclasses import dataclass
import math
from typing import ClassVar

import numpy as np

from dynarray_ros.acoustics.compiled_loops import evidence_loops
from dynarray_ros.core.median import median
from dynarray_ros.core.spatial_grid import GridSpec
from dynarray_ros.core.tunables import check_settings, OPEN_MARGIN, tunable

STATE_VERSION = 1
# cells sampled for a measurement's background median: O(1) per packet, ample for a median
_BACKGROUND_SAMPLE = 8192
SCALINGS = ('median', 'minmax')


@dataclass(frozen=True)
class EvidenceSettings:
    """Tunables of the log-odds evidence grid (array file section ``tuning.evidence``)."""

    SECTION: ClassVar[str] = 'evidence'
    # probabilities strictly inside (0, 0.5) and (0.5, 1): the worst cell counts against, the best for
    p_min: float = tunable(0.01, 'probability the inverse sensor model gives the worst cell (the paper: '
                                 '0.01)', lo=OPEN_MARGIN, hi=0.5 - OPEN_MARGIN)
    p_max: float = tunable(0.99, 'probability the inverse sensor model gives the best cell (the paper: '
                                 '0.99)', lo=0.5 + OPEN_MARGIN, hi=1 - OPEN_MARGIN)
    forgetting: float = tunable(0.0, 'fraction of the log-odds forgotten per update (0: static source)',
                                lo=0, hi=0.999)
    scaling: str = tunable('median', 'inverse sensor model: background (median) at 0.5, or the paper\'s '
                                     'linear min-max map', choices=SCALINGS)
    flat_tolerance: float = tunable(1e-6, 'a measurement whose max - min is below this adds nothing',
                                    lo=0, hi=1)

    def __post_init__(self):
        """Check every field against its declaration (the fields have no relations to check)."""
        check_settings(self)


def logit(p):
    """Log-odds ``log(p / (1 - p))`` of probabilities ``p`` (any shape)."""
    p = np.asarray(p)
    return np.log(p / (1.0 - p))


def sigmoid(log_odds):
    """Probability ``1 / (1 + exp(-l))`` of log-odds ``l`` (any shape), overflow-safe."""
    lo = np.asarray(log_odds, dtype=float)
    return 0.5 * (1.0 + np.tanh(0.5 * lo))


class EvidenceGrid:
    """
    Log-odds evidence that a sound source occupies each cell of a world-fixed ``GridSpec``.

    Parameters
    ----------
    grid : GridSpec
        The cells.
    p_min, p_max : float
        Range of the inverse sensor model, 0 < p_min < 0.5 < p_max < 1.
    forgetting : float
        Fraction in [0, 1) of the log-odds forgotten per update (0 = static source).
    flat_tolerance : float
        A measurement whose range ``max - min`` is below this is uninformative.
    scaling : {'median', 'minmax'}
        Inverse sensor model: background (median) at 0.5 as in the module docstring, or the
        paper's plain linear map of [min, max] onto [p_min, p_max].

    Attributes
    ----------
    log_odds : ndarray (n_cells,) float64
        Accumulated evidence (0 = prior 0.5); reading it applies any deferred addition first (``defer``),
        so it is always the whole evidence.
    n_updates : int
        Measurements applied (flat ones included).
    n_flat : int
        Flat measurements, which changed nothing.

    """

    def __init__(self, grid: GridSpec, p_min=0.01, p_max=0.99, forgetting=0.0, flat_tolerance=1e-6,
                 scaling='median'):
        if not isinstance(grid, GridSpec):
            raise TypeError(f'grid must be a GridSpec, got {type(grid).__name__}')
        p_min, p_max, forgetting = float(p_min), float(p_max), float(forgetting)
        if not 0.0 < p_min < 0.5 < p_max < 1.0:
            raise ValueError(f'need 0 < p_min < 0.5 < p_max < 1, got p_min={p_min}, p_max={p_max}')
        if not 0.0 <= forgetting < 1.0:
            raise ValueError(f'forgetting must be in [0, 1), got {forgetting}')
        self.grid = grid
        self.p_min = p_min
        self.p_max = p_max
        self.forgetting = forgetting
        self.flat_tolerance = float(flat_tolerance)
        if scaling not in SCALINGS:
            raise ValueError(f"scaling must be 'median' or 'minmax', got {scaling!r}")
        self.scaling = scaling
        self._log_odds = np.zeros(grid.n_cells)
        self._deferred = None
        self.n_updates = 0
        self.n_flat = 0
        self.last_statistics = (math.nan, math.nan, math.nan)   # of the last ``update``
        stride = max(1, grid.n_cells // _BACKGROUND_SAMPLE)
        self._sample = slice(0, None, stride)
        self._scratch = {}

    @classmethod
    def from_settings(cls, grid: GridSpec, settings: EvidenceSettings):
        """Return an empty grid with the sensor model and forgetting of ``settings``."""
        return cls(grid, p_min=settings.p_min, p_max=settings.p_max, forgetting=settings.forgetting,
                   flat_tolerance=settings.flat_tolerance, scaling=settings.scaling)

    @property
    def log_odds(self):
        """The log-odds (n_cells,) float64, with the deferred addition applied (see ``defer``)."""
        if self._deferred is not None:
            self._deferred.apply(self._log_odds)
        return self._log_odds

    @log_odds.setter
    def log_odds(self, values):
        self._log_odds = values
        if self._deferred is not None:
            self._deferred.discard()

    @property
    def stored_log_odds(self):
        """The log-odds array without the deferred addition (for the owner of that addition)."""
        return self._log_odds

    def defer(self, addition):
        """
        Register ``addition``, an addition to the log-odds kept aside until they are read.

        ``addition`` has ``apply(log_odds)`` (add itself to the array in place and become zero),
        ``discard()`` (become zero) and ``scale(factor)`` (forgetting); a previous one is applied first.
        A per-packet addition that is cheaper to hold in a smaller form (one value per block of cells)
        then costs a pass over the grid only when the grid is read, not on every packet.
        """
        if self._deferred is not None and self._deferred is not addition:
            self._deferred.apply(self._log_odds)
        self._deferred = addition

    def release(self, addition):
        """Apply ``addition`` if it is the registered one (``defer``) and unregister it."""
        if self._deferred is addition:
            addition.apply(self._log_odds)
            self._deferred = None

    def reset(self):
        """Forget all evidence (every cell back to the 0.5 prior)."""
        if self._deferred is not None:
            self._deferred.discard()
        self._log_odds[:] = 0.0
        self.n_updates = 0
        self.n_flat = 0

    def measurement_probability(self, likelihood):
        """
        Inverse sensor model: probability (n_cells,) float32 in [p_min, p_max] of one measurement.

        ``likelihood`` (n_cells,) finite values (any scale).  Returns None for a flat measurement.
        """
        f = self._check(likelihood)
        model = self.sensor_model(float(f.max()), float(f.min()), self._background(f))
        if model is None:
            return None
        return self._centred_probability(f, model) + np.float32(0.5)

    @property
    def background_cells(self):
        """The cells (a slice of flat indices) whose median is a measurement's background level."""
        return self._sample

    def _background(self, f):
        return median(f[self._sample]) if self.scaling == 'median' else math.nan

    def sensor_model(self, f_max, f_min, background):
        """
        Return the inverse sensor model ``(b, lo, hi)`` of a measurement of these statistics (None: flat).

        ``f_max``, ``f_min``: the measurement's extremes; ``background``: the median of its values on
        ``background_cells`` (read with ``scaling='median'`` only).  ``b`` is the level mapped to 0.5,
        ``lo`` and ``hi`` the slopes (probability per likelihood unit) below and above it.
        Raises ``ValueError`` when an extreme is NaN or Inf.
        """
        if not math.isfinite(f_max) or not math.isfinite(f_min):
            raise ValueError('likelihood contains NaN or Inf')
        if not f_max - f_min > self.flat_tolerance:
            return None
        if self.scaling == 'median':
            b = min(max(background, f_min), f_max)
        else:
            # the paper's linear min-max map: the 0.5 level sits where it falls
            b = f_min + (0.5 - self.p_min) / (self.p_max - self.p_min) * (f_max - f_min)
        hi = (self.p_max - 0.5) / (f_max - b) if f_max > b else 0.0
        lo = (0.5 - self.p_min) / (b - f_min) if b > f_min else 0.0
        return b, lo, hi

    def _centred_probability(self, f, model, scale=1.0):
        """
        ``scale * (p - 0.5)`` float32 of the sensor ``model`` for values ``f`` (1-D), in a scratch buffer.

        ``scale`` a power of two: it is folded into the slopes and clip bounds, where multiplying by it is
        exact, so the result has the bits of scaling ``p - 0.5`` afterwards.  Two affine maps, slope lo
        below the background and hi above it: ``d * hi`` and ``d * lo`` are ordered as the slopes above 0
        and the other way below, so the larger (or, with hi < lo, the smaller) of the two products is each
        entry's own; then the clip to ``[p_min, p_max] - 0.5``.  One compiled pass
        (``evidence_loops.sensor_map``: numpy's float32 operations in numpy's order, so its bits).
        """
        b, lo, hi = model
        factor = np.float32(scale)
        out = self._scratch.get(f.shape)
        if out is None:
            # reused between updates: fresh multi-MB arrays would page-fault on every packet
            out = self._scratch[f.shape] = np.empty(f.shape, np.float32)
        bottom, top = (float(np.float32(p - 0.5) * factor) for p in (self.p_min, self.p_max))
        slopes = (float(np.float32(lo) * factor), float(np.float32(hi) * factor))
        f = np.ascontiguousarray(f)
        evidence_loops.sensor_map(f, float(np.float32(b)), *slopes, bottom, top, hi >= lo, out)
        return out

    def _half_log_odds(self, values, model):
        """``atanh(2 (p - 0.5))`` float32 (a scratch buffer): half the log-odds ``log(p / (1 - p))``."""
        x = self._centred_probability(values, model, scale=2.0)
        # log(p / (1 - p)) with p = 0.5 + x is 2 atanh(2 x): one transcendental pass (x holds 2 x already)
        return np.arctanh(x, out=x)

    def log_odds_increment(self, values, model):
        """
        Return the log-odds (float32, shaped as ``values``, a scratch buffer) the sensor ``model`` adds.

        Valid until the next call with values of the same shape.
        """
        x = self._half_log_odds(values, model)
        x *= np.float32(2.0)
        return x

    def begin_update(self, model):
        """
        Count one measurement and forget: the first step of every update.

        ``model`` None (flat): counted as such; returns whether the measurement's log-odds are to be added.
        """
        self.n_updates += 1
        if self.forgetting > 0.0:
            self._log_odds *= 1.0 - self.forgetting
            if self._deferred is not None:
                self._deferred.scale(1.0 - self.forgetting)
        if model is None:
            self.n_flat += 1
            return False
        return True

    def _check(self, likelihood):
        f = np.asarray(likelihood)
        if f.shape != (self.grid.n_cells,):
            raise ValueError(f'likelihood must have shape ({self.grid.n_cells},), got {f.shape}')
        if f.dtype not in (np.float32, np.float64):
            f = f.astype(np.float64)
        return f

    def update(self, likelihood):
        """
        Fuse one measurement (n_cells,): forget, then add its inverse-sensor-model log-odds.

        Returns True when the measurement was informative, False when flat (nothing added). Its
        ``(max, min, background median)`` are kept in ``last_statistics`` (the median NaN with 'minmax').
        """
        f = self._check(likelihood)
        self.last_statistics = (float(f.max()), float(f.min()), self._background(f))
        model = self.sensor_model(*self.last_statistics)
        if not self.begin_update(model):
            return False
        # += log_odds_increment, in one pass: the doubling and the float64 sum (the same bits)
        evidence_loops.add_doubled(self.log_odds, self._half_log_odds(f, model))
        return True

    def add_probability(self, p):
        """Fuse a ready inverse-sensor-model probability map (n_cells,) in (0, 1) (forgetting applies)."""
        p = np.asarray(p, dtype=float)
        if p.shape != (self.grid.n_cells,) or not np.all((p > 0) & (p < 1)):
            raise ValueError(f'p must have shape ({self.grid.n_cells},) with values in (0, 1)')
        self.n_updates += 1
        if self.forgetting > 0.0:
            self.log_odds *= 1.0 - self.forgetting
        self.log_odds += logit(np.clip(p, self.p_min, self.p_max))

    def probability(self):
        """Return each cell's occupancy probability, shape (n_cells,)."""
        return sigmoid(self.log_odds)

    def half_life_updates(self):
        """Return the number of updates after which old evidence halves (inf without forgetting)."""
        if self.forgetting == 0.0:
            return math.inf
        return math.log(0.5) / math.log(1.0 - self.forgetting)

    def to_state(self):
        """Return the persistable state: dict of numpy arrays and scalars (e.g. for ``numpy.savez``)."""
        return {
            'version': np.int64(STATE_VERSION),
            'log_odds': self.log_odds.copy(),
            'n_updates': np.int64(self.n_updates),
            'n_flat': np.int64(self.n_flat),
            'grid_min': np.array(self.grid.min),
            'grid_max': np.array(self.grid.max),
            'grid_resolution': np.float64(self.grid.resolution),
            'p_min': np.float64(self.p_min),
            'p_max': np.float64(self.p_max),
            'forgetting': np.float64(self.forgetting),
            'scaling': np.str_(self.scaling),
        }

    @classmethod
    def from_state(cls, state, grid=None):
        """
        Rebuild a grid from ``to_state()`` output (a dict or a loaded ``.npz``).

        When ``grid`` is given it must equal the stored one, else ``ValueError`` names the mismatch.
        """
        try:
            version = int(state['version'])
            stored = GridSpec(np.asarray(state['grid_min']), np.asarray(state['grid_max']),
                              float(state['grid_resolution']))
            log_odds = np.asarray(state['log_odds'], dtype=float)
        except KeyError as err:
            raise ValueError(f'evidence state lacks key {err}') from None
        if version != STATE_VERSION:
            raise ValueError(f'evidence state version {version} is not supported (expected {STATE_VERSION})')
        if grid is not None and grid != stored:
            raise ValueError(f'evidence state grid {stored} differs from the configured grid {grid}')
        if log_odds.shape != (stored.n_cells,) or not np.all(np.isfinite(log_odds)):
            raise ValueError(f'evidence log_odds must be finite with shape ({stored.n_cells},)')
        scaling = str(state['scaling']) if 'scaling' in state else 'median'
        out = cls(stored, float(state['p_min']), float(state['p_max']), float(state['forgetting']),
                  scaling=scaling)
        out.log_odds[:] = log_odds
        out.n_updates = int(state['n_updates'])
        out.n_flat = int(state.get('n_flat', 0))
        return out
