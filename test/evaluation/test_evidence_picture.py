# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""The evidence picture: cells back onto the grid, relative evidence, and a PNG with both views."""

import numpy as np

from dynarray_ros.core.spatial_grid import GridSpec
from dynarray_ros.evaluation.evidence_picture import (evidence_from_cells, relative_evidence,
                                                      save_evidence_picture)

GRID = GridSpec(np.array([0.0, 0.0, 0.0]), np.array([1.0, 0.5, 0.5]), 0.1)


def test_listed_cells_land_on_their_index_and_the_rest_is_zero():
    centres = GRID.centers()
    pick = [3, 17, GRID.n_cells - 1]
    points = np.vstack([centres[pick], [[5.0, 5.0, 5.0]]])  # the last one is outside the grid
    out = evidence_from_cells(GRID, points, [1.0, 2.0, 3.0, 9.0])
    assert out.shape == (GRID.n_cells,) and out[pick].tolist() == [1.0, 2.0, 3.0]
    assert np.count_nonzero(out) == 3


def test_relative_evidence_is_clipped_to_the_maximum_and_zero_without_evidence():
    lo = np.zeros(GRID.n_cells)
    lo[:3] = [4.0, 2.0, -1.0]
    vol = relative_evidence(GRID, lo)
    assert vol.shape == GRID.shape and vol.flat[0] == 1.0 and vol.flat[1] == 0.5 and vol.flat[2] == 0.0
    assert not relative_evidence(GRID, -np.ones(GRID.n_cells)).any()


def test_picture_is_written_with_every_mark(tmp_path):
    lo = np.zeros(GRID.n_cells)
    lo[GRID.index_of(np.array([0.55, 0.25, 0.25]))] = 3.0
    path = tmp_path / 'sub' / 'evidence.png'
    save_evidence_picture(path, GRID, lo, truth=[0.5, 0.2, 0.2], estimate=[0.55, 0.25, 0.25],
                          microphones={'w_a': [0.1, 0.1, 0.3]}, robot_path=[[0.0, 0.0], [0.5, 0.1]],
                          title='test')
    assert path.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n' and path.stat().st_size > 10000
