# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The evaluation: its building blocks, and ``evaluate --quick`` against the issue's targets.

``--quick`` runs 2 experiment-A trials (all 3/4/5-position combinations of 17 pair positions), 3
experiment-B trials and 4 Figure 3 points. Every target is asserted as it stands in the issue (no slack):
the quick run measured (camera positions, m) A 3D 0.108 / 0.040 / 0.031, 2D of 3D 0.085 / 0.033 / 0.026
for 3 / 4 / 5 positions, B 0.009 (earlier code with 3 sub-cell subdivisions: 0.145 / 0.041 / 0.026,
0.115 / 0.035 / 0.022, 0.027), so each sits at 60 % or less of its target; the full run
(docs/evaluation.md) is the reference. The 3-position target was missed until the sub-cell refinement
with floor-image scoring (``source_refinement.refine_sources``): the weighted centroid of the
largest-``L_c`` cluster gave 0.35 m in the full run.
"""

import csv
import math
from pathlib import Path
import re
import subprocess
import sys

import numpy as np
import pytest

from dynarray_ros.acoustics.source_extraction import ExtractionSettings
from dynarray_ros.acoustics.source_localization import SourceLocalizer
from dynarray_ros.core.microphone import KnownMicrophone
from dynarray_ros.core.spatial_grid import GridSpec
from dynarray_ros.evaluation import sound_levels
from dynarray_ros.evaluation import trial_statistics
from dynarray_ros.simulation.room_acoustics import ShoeboxRoom
from dynarray_ros.simulation.source_signals import source_signal

ROOT = Path(__file__).resolve().parents[2]
TARGET_3D = {3: 0.25, 4: 0.18, 5: 0.15}
TARGET_2D = {3: 0.18, 4: 0.14, 5: 0.12}
TARGET_B = 0.15


def test_a_weighting_reference_values():
    a = sound_levels.a_weighting_db([100.0, 1000.0, 4000.0])
    np.testing.assert_allclose(a, [-19.1, 0.0, 1.0], atol=0.1)


@pytest.mark.parametrize('reference', ['1m', 'microphones'])
def test_acoustics_reach_the_requested_dba_levels(reference):
    fs = 11025.0
    room = ShoeboxRoom(np.array([6.0, 5.0, 3.0]), 0.4, seed=1)
    sig = source_signal('radio', 6.0, fs, 1)
    mics = np.array([[2.0, 2.0, 1.0], [4.0, 3.0, 1.5], [0.8, 1.0, 0.8]])
    levels = sound_levels.Levels(ego_dba=None, source_reference=reference)
    ac = sound_levels.build_acoustics(room, np.array([3.0, 2.5, 1.2]), fs, sig, levels, mics, seed=2)
    comp = ac.render_components(mics, 2.5, int(2 * fs), include=('source', 'ambient', 'sensor'))
    if reference == '1m':
        src_a = sound_levels.a_weighted_level(sig[:int(4 * fs)], fs)   # the direct sound 1 m away: 65 dBA
    else:
        src_a = np.mean(sound_levels.a_weighted_level(comp['source'], fs))   # at the microphones: 65 dBA
    amb_a = np.mean(sound_levels.a_weighted_level(comp['ambient'], fs))
    assert amb_a - src_a == pytest.approx(49.0 - 65.0, abs=1.0)
    sensor = 10 * np.log10(np.mean(comp['sensor'] ** 2))
    assert sensor - ac.ambient_noise_db == pytest.approx(-30.0, abs=0.5)


def test_per_position_log_odds_add_up_to_the_sequential_grid():
    """The combinations' shortcut: summing positions' grids equals feeding all their packets in turn."""
    grid = GridSpec(np.array([-1.0, -1.0, 0.0]), np.array([1.0, 1.0, 1.0]), 0.1)
    rng = np.random.default_rng(0)
    fs = 11025.0
    positions = [np.array([[-0.5, -0.6, 0.3], [0.6, -0.4, 0.5]]),
                 np.array([[-0.7, 0.5, 0.8], [0.4, 0.7, 0.2]])]
    seq = SourceLocalizer(grid, fs, extraction=ExtractionSettings(every_packet=False))
    each = SourceLocalizer(grid, fs, extraction=ExtractionSettings(every_packet=False))
    parts = []
    for k, pos in enumerate(positions):
        known = {n: KnownMicrophone(n, i, pos[i], 0.0) for i, n in enumerate(('a', 'b'))}
        each.reset()
        for j in range(3):
            x = rng.standard_normal(2100)
            frames = np.stack([x[40:2088], x[40 - 3 * k - j:2088 - 3 * k - j]])
            seq.process_packet(frames, ['a', 'b'], k + 0.2 * j, known)
            each.process_packet(frames, ['a', 'b'], k + 0.2 * j, known)
        parts.append(each.evidence.log_odds.copy())
    np.testing.assert_allclose(parts[0] + parts[1], seq.evidence.log_odds, rtol=1e-6, atol=1e-6)


def test_acceptance_threshold_and_curves():
    L = [10.0, 50.0, 20.0, 40.0, 30.0]
    thr = trial_statistics.acceptance_threshold(L, 0.8)
    assert thr == 20.0 and np.mean(np.array(L) >= thr) == pytest.approx(0.8)
    cur = trial_statistics.threshold_curves(L, [0.1, 0.5, 0.1, 0.3, 0.1], [0.0, 25.0, 60.0])
    np.testing.assert_allclose(cur['accepted'], [1.0, 0.6, 0.0])
    np.testing.assert_allclose(cur['positive'], [0.6, 0.2, 0.0])
    np.testing.assert_allclose(cur['negative'], [0.4, 0.4, 0.0])
    assert cur['mean_error'][1] == pytest.approx(0.3) and math.isnan(cur['mean_error'][2])


def _rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


@pytest.mark.slow
def test_quick_run_meets_the_targets(tmp_path):
    out = tmp_path / 'eval'
    proc = subprocess.run([sys.executable, '-m', 'dynarray_ros.cli.evaluate', '--quick', '--output',
                           str(out)], cwd=ROOT, capture_output=True, text=True, timeout=600)
    print(proc.stdout[-6000:], proc.stderr[-3000:])
    assert proc.returncode == 0, proc.stderr
    # progress: one line per trial with elapsed time and ETA
    progress = [ln for ln in proc.stdout.splitlines() if ln.startswith('[') and 'ETA' in ln]
    assert len(progress) == 2 + 3 + 4
    for name in ('results.md', 'table1.csv', 'experiment_b.csv', 'figure3.csv', 'figure3.png',
                 'figure5.png', 'experiment_b.png'):
        assert (out / name).is_file(), name
    table = {(r['variant'], int(r['positions'])): r for r in _rows(out / 'table1.csv')}
    for variant in ('camera', 'known'):
        for n in (3, 4, 5):
            r = table[(variant, n)]
            assert float(r['accepted']) >= 0.8
            assert float(r['mean_3d']) <= TARGET_3D[n], (variant, n, r)
            assert float(r['mean_2d']) <= TARGET_2D[n], (variant, n, r)
            assert float(r['mean_plane']) <= TARGET_2D[n], (variant, n)
            assert float(r['mean_3d_margin']) <= TARGET_3D[n], (variant, n, r)
        # where the geometry is ambiguous (3 positions) accepting by the ambiguity margin rejects the
        # ghosts that L_c accepts: measured 0.049 vs 0.108 m (camera), 0.013 vs 0.034 m (known); earlier
        # code with 3 subdivisions 0.060 vs 0.145 m and 0.020 vs 0.074 m
        r3 = table[(variant, 3)]
        assert float(r3['mean_3d_margin']) < 0.7 * float(r3['mean_3d']), (variant, r3)
        # the refinement is what meets the 3-position target: the paper's centroid estimate of the
        # same grids is far worse (measured 0.26 m, camera and known)
        assert float(r3['mean_3d_centroid']) > 1.5 * float(r3['mean_3d']), (variant, r3)
    # the camera variant really used camera positions: errors of millimetres to centimetres, not zero
    text = (out / 'results.md').read_text()
    median_mm = float(re.search(r'microphone error per image: median ([0-9.]+) mm', text).group(1))
    assert 1.0 < median_mm < 30.0
    b = {r['configuration']: r for r in _rows(out / 'experiment_b.csv')}
    for variant in ('camera', 'known'):
        assert float(b[variant]['mean_3d']) <= TARGET_B, b[variant]
    # the wireless microphones are what makes 3D localization work
    assert float(b['robot_only']['mean_3d']) > 2 * float(b['camera']['mean_3d'])
    for r in _rows(out / 'experiment_b_trials.csv'):
        assert sorted(r['found'].split()) == ['wireless_a', 'wireless_b']
        # the paper's sampling: two locations with a microphone in view, two without
        views = r['in_view'].split('|')
        assert len(views) == 4 and sum(v != '-' for v in views) == 2, r['in_view']
    # Figure 3 check: within 15 %, or within 0.06 samples of delay (what one packet's GCC-PHAT resolves):
    # near the axis of a short pair the 5 deg tolerance is only a fifth of a sample of delay
    for r in _rows(out / 'figure3.csv'):
        sim, closed = float(r['simulated_max_error_m']), float(r['closed_form_m'])
        delay_samples = abs(sim - closed) * math.sin(math.radians(float(r['theta_deg']))) / 343.0 * 11025.0
        assert abs(sim / closed - 1) <= 0.15 or delay_samples <= 0.06, r


@pytest.mark.parametrize('value', ['1.5', '-0.2', 'carpet'])
def test_evaluate_refuses_a_bad_floor_reflection(value, capsys):
    from dynarray_ros.cli.evaluate import main
    with pytest.raises(SystemExit) as info:
        main(['--experiments', 'fig3', '--floor-reflection', value])
    assert info.value.code == 2
    assert 'floor-reflection' in capsys.readouterr().err
