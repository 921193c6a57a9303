# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Quick form of ``bench/offset_bound.py``: the bound orders nominal < efficient < offsets taken as zero."""

from pathlib import Path
import sys

import numpy as np

from dynarray_ros.evaluation import scenes

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / 'bench'))

import offset_bound  # noqa: E402


def test_offsets_cost_most_when_taken_as_exact_and_least_with_their_prior():
    rng = np.random.default_rng(1)
    for seed in (0, 1, 2):
        H, n_mic, n_loc = offset_bound.design(scenes.random_scene(seed))
        assert H.shape == (4 * 4 * 2, 3 + 3 * n_mic + n_loc)      # 4 stops x 4 microphones x 2 paths
        nominal, efficient, least_squares = offset_bound.bounds(H, n_mic, n_loc, 27e-6, rng)
        assert 0.0 < nominal < efficient < least_squares < 0.2, (nominal, efficient, least_squares)


def test_the_design_is_the_arrival_times_derivative():
    """Finite differences of the arrival time of the direct sound at the first microphone, first stop."""
    scene = scenes.random_scene(0)
    H = offset_bound.design(scene)[0]
    mic = scene.mic_positions(0)[0]

    def arrival(src):
        return np.linalg.norm(src - mic) / scene.speed_of_sound

    step = 1e-6
    numeric = [(arrival(scene.source_position + step * e) - arrival(scene.source_position)) / step
               for e in np.eye(3)]
    np.testing.assert_allclose(H[0, :3], numeric, rtol=1e-4)
