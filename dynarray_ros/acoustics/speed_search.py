# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Speed-of-sound search: the refinement run at a few speeds of sound around the configured one, the best kept.

Why: the refinement's score of a source hypothesis is the GCC-PHAT energy summed over every packet and pair
at the point's direct and floor-image delays, and delays are path differences over ``c``. With ``c`` off by
1.5 % the delays of the 3-5 m paths of a room are off by 5-7 cm of path, the shells of the pairs no longer
meet and the best point scores less; at the right ``c`` they meet again. The stored tables do not depend on
``c`` (they are functions of the delay), so each candidate speed costs one refinement, not one pass over the
packets. Measured on the scenes of ``bench/model_mismatch.py`` (seeds 0-4, rendered at 0.985, 1 and
1.015 x 343 m/s, the localizer at 343 m/s): the best score over 0.97-1.03 x 343 m/s picked the rendered
speed in all 15 cases (the largest ``L_c`` had picked the wrong one in 6 of 9).

``SpeedSearch`` scores the factors ``1 + k step`` (``|k step| <= range``) of the configured speed, then the
vertex of the parabola through the best factor and its two neighbours, and returns the refinement at the
best of them. A ``FloorReflection`` read at another speed is a shallow copy of the store (the same tables,
which the copy sees grow) with its ``speed_of_sound`` replaced; each keeps its own ``EnergyCache``, so a
call after one more packet reads only the geometries that changed, at every speed.
"""

import copy
import math

import numpy as np

from dynarray_ros.acoustics.floor_reflection import EnergyCache

#: factors closer than this count as the same speed (the parabola's vertex on a step's point)
_SAME_FACTOR = 1e-6


def parabola_vertex(x, y):
    """
    Abscissa of the vertex of the parabola through three points ``x`` (3,) and ``y`` (3,), x ascending.

    None when the points are not concave (no maximum between them: collinear or convex).
    """
    (x0, x1, x2), (y0, y1, y2) = (float(v) for v in x), (float(v) for v in y)
    den = (x0 - x1) * (x0 - x2) * (x1 - x2)
    a = (x2 * (y1 - y0) + x1 * (y0 - y2) + x0 * (y2 - y1)) / den
    if not a < 0.0:
        return None
    b = (x2 * x2 * (y0 - y1) + x1 * x1 * (y2 - y0) + x0 * x0 * (y1 - y2)) / den
    return -b / (2.0 * a)


class SpeedSearch:
    """
    The refinement at the speed of sound, among ``factors`` of the configured one, that scores best.

    Parameters
    ----------
    speed_of_sound : float
        The configured speed, m/s.
    speed_range : float
        Largest relative deviation searched (0.03: +-3 %, about +-17 degC).
    speed_step : float
        Relative spacing of the factors searched (<= ``speed_range``).
    image_weight : float or None
        The refinement's ``EnergyCache`` weight (``RefinementSettings.cache_weight``).

    Attributes
    ----------
    speed_of_sound : float or None
        The speed of the last ``best`` call's result, m/s (None before the first).
    scores : dict
        factor -> best score of the last call.

    """

    def __init__(self, speed_of_sound, speed_range, speed_step, image_weight):
        self.configured = float(speed_of_sound)
        n = int(math.floor(float(speed_range) / float(speed_step) + _SAME_FACTOR))
        self.factors = 1.0 + float(speed_step) * np.arange(-n, n + 1)
        self.image_weight = image_weight
        self._views = {}        # factor -> (floor it views, view, cache)
        self.speed_of_sound = None
        self.scores = {}

    def _view(self, floor, factor, cache):
        """Return the store ``floor`` read at ``factor`` x its speed and the view's cache (``cache`` at 1)."""
        if abs(factor - 1.0) < _SAME_FACTOR:
            return floor, cache
        held = self._views.get(factor)
        if held is None or held[0] is not floor:
            view = copy.copy(floor)    # shares the stored tables (the same deque), not the speed
            view.speed_of_sound = floor.speed_of_sound * factor
            held = (floor, view, EnergyCache(self.image_weight))
            self._views[factor] = held
        return held[1], held[2]

    def best(self, refine, floor, cache):
        """
        ``refine(floor_view, cache) -> list[SourceCluster]`` at each factor; the best-scoring result.

        A result's score is its first entry's ``score`` (-inf when empty). Views of a vertex that is not a
        step's factor are dropped after the call (the next call's vertex is another one).
        """
        results = {}

        def run(f):
            view, c = self._view(floor, f, cache)
            out = refine(view, c)
            results[f] = (out[0].score if out else -math.inf, out)

        for f in self.factors:
            run(float(f))
        steps = [results[float(f)][0] for f in self.factors]
        b = int(np.argmax(steps))
        if 0 < b < len(self.factors) - 1 and all(math.isfinite(s) for s in steps[b - 1:b + 2]):
            vertex = parabola_vertex(self.factors[b - 1:b + 2], steps[b - 1:b + 2])
            if vertex is not None and all(abs(vertex - f) > _SAME_FACTOR for f in self.factors):
                run(float(vertex))
        for f in [f for f in self._views if all(abs(f - g) > _SAME_FACTOR for g in self.factors)]:
            if f not in results:
                del self._views[f]
        best = max(results, key=lambda f: results[f][0])
        self.scores = {f: s for f, (s, _) in results.items()}
        self.speed_of_sound = self.configured * best
        return results[best][1]
