# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
A small version of the Figure 2 study (bench/figure2.py) and the Bayer demosaic comparison.

The whole procedure runs on renders with realistic defaults: board calibration -> fiducial focal
refinement -> inter-fiducial distances; only the sample counts are reduced (the full study and its numbers
are in docs/vision_accuracy.md).
"""

from pathlib import Path
import sys

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / 'bench'))
import figure2  # noqa: E402


@pytest.fixture(scope='module')
def quick_study():
    return figure2.run(trials=5, frames=2, seed=3, n_board_views=8, n_ref_scenes=4, ref_frames=2, board_spp=6,
                       depth_seps=(1.0, 2.0), horizontal_seps=(1.5,), log=lambda *a: None)


def _row(result, test, s):
    return next(r for r in result['tests'][test] if r['separation'] == s)


@pytest.mark.slow
def test_calibration_procedure_lands_near_the_true_focal_length(quick_study):
    cal = quick_study['calibration']
    assert abs(cal['refined_fx'] / cal['true_fx'] - 1) < 0.006
    assert cal['board_rms_px'] < 0.2
    assert cal['refinement_mae_after_cm'] <= cal['refinement_mae_before_cm'] + 1e-9


@pytest.mark.slow
def test_horizontal_separation_meets_the_half_centimetre_target(quick_study):
    row = _row(quick_study, 'horizontal', 1.5)
    assert row['missing_frames'] <= 2
    assert row['frame_mae_cm'] < 0.5


@pytest.mark.slow
def test_depth_separation_errors(quick_study):
    # 1 m in depth (far tag 2.5 m away, 27 px): 0.07-0.16 cm over five calibration draws
    assert _row(quick_study, 'depth', 1.0)['frame_mae_cm'] < 0.5
    # 2 m in depth (far tag 3.48 m away, 19 px): 0.12-0.38 cm over five calibration draws of the full
    # procedure with the raw-mosaic corner fit (docs/vision_accuracy.md), 0.11 cm (sd 0.12) in this draw
    far = _row(quick_study, 'depth', 2.0)
    assert far['n_frames'] >= 8 and far['gross_frames'] == 0
    assert far['frame_mae_cm'] < 0.5
    assert far['frame_std_cm'] < 0.3


@pytest.mark.slow
def test_edge_aware_demosaic_beats_bilinear_on_distance_error():
    """Same scenes, same noise: the edge-aware demosaic blurs the tag border less, so distances err less."""
    for pattern_fit, factor in ((False, 0.8), (True, 1.0)):
        errors = figure2.demosaic_comparison(n_scenes=10, seed=11, methods=('bilinear', 'edge_aware'),
                                             pattern_fit=pattern_fit)
        for method, e in errors.items():
            assert not np.any(np.isnan(e)), f'{method}: a tag was missed'
        mae = {m: float(np.mean(np.abs(e))) for m, e in errors.items()}
        # edge fit alone: the demosaic's border blur moves its edges (measured 0.68 vs 0.93 cm); the
        # pattern fit models the blur and gains less from the sharper demosaic (0.21 vs 0.24 cm)
        assert mae['edge_aware'] < factor * mae['bilinear'], (pattern_fit, mae)
