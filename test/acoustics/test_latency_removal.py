# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Channel latency removal: exact against integer-sample shifts, and a 3 ms receiver localized right."""

import copy
import threading

import numpy as np
import pytest
import yaml

from dynarray_ros.acoustics.gcc_phat import (advance_spectra, band_bins, bin_omegas, channel_spectra,
                                             direct_energy, phat_cross_spectra)
from dynarray_ros.acoustics.packet_fusion import PacketFusion
from dynarray_ros.acoustics.source_localization import SourceLocalizer
from dynarray_ros.acoustics.source_refinement import RefinementSettings
from dynarray_ros.acoustics.spatial_likelihood import LikelihoodSettings, SpatialLikelihood
from dynarray_ros.core.array_config import default_array_file, parse_array_config
from dynarray_ros.core.diagnostics import Diagnostics
from dynarray_ros.core.geometry import PoseBuffer
from dynarray_ros.core.microphone import KnownMicrophone
from dynarray_ros.core.spatial_grid import GridSpec
from dynarray_ros.simulation.acoustic_simulator import AcousticScene
from dynarray_ros.simulation.channel_latency import delay_rows

FS = 11025.0
C = 343.0
N = 2048


def test_advance_undoes_an_integer_sample_circular_shift_exactly():
    x = np.random.default_rng(0).standard_normal((3, N))
    shifted = x.copy()
    shifted[1] = np.roll(x[1], 5)
    shifted[2] = np.roll(x[2], 12)
    spectra = channel_spectra(shifted, window=None)
    fixed = advance_spectra(spectra, [0.0, 5 / FS, 12 / FS], N, FS)
    np.testing.assert_allclose(fixed, channel_spectra(x, window=None), rtol=0, atol=1e-9)
    # a row without latency is returned bit for bit
    np.testing.assert_array_equal(fixed[0], spectra[0])


def test_advancing_equals_shifting_the_delay_axis():
    # E_corrected(tau) = E(tau + d_b - d_a) of the uncorrected channels, for any (fractional) latencies
    x = np.random.default_rng(1).standard_normal((2, N))
    d = np.array([0.4e-3, 3.123e-3])
    bins = band_bins(N, FS)
    omegas = bin_omegas(bins, N, FS)
    spectra = channel_spectra(x)
    plain = phat_cross_spectra(spectra, [[0, 1]], bins)[0]
    fixed = phat_cross_spectra(advance_spectra(spectra, d, N, FS), [[0, 1]], bins)[0]
    taus = np.linspace(-5e-3, 5e-3, 101)
    np.testing.assert_allclose(direct_energy(fixed, omegas, taus),
                               direct_energy(plain, omegas, taus + d[1] - d[0]), atol=1e-12)


def test_bad_latencies_are_refused():
    spectra = channel_spectra(np.ones((2, 16)))
    with pytest.raises(ValueError):
        advance_spectra(spectra, [0.0], 16, FS)
    with pytest.raises(ValueError):
        advance_spectra(spectra, [0.0, np.nan], 16, FS)
    with pytest.raises(ValueError):
        SpatialLikelihood(GridSpec([0, 0, 0], [1, 1, 1], 0.5), FS, C, latencies={'a': -1e-3})


def test_likelihood_and_pair_tables_see_the_corrected_channel():
    # a rectangular window commutes with a circular shift: channel 2 rolled by 9 samples with latency
    # 9 / FS gives the likelihood -- and the pair tables the floor-reflection store reads -- of the
    # unshifted packet
    grid = GridSpec([-2.0, -2.0, 0.0], [2.0, 2.0, 2.0], 0.2)
    rng = np.random.default_rng(2)
    frames = rng.standard_normal((3, N))
    frames[1] = np.roll(frames[0], 3) + 0.3 * rng.standard_normal(N)
    frames[2] = np.roll(frames[0], -4) + 0.3 * rng.standard_normal(N)
    late = frames.copy()
    late[2] = np.roll(frames[2], 9)
    ids = ['a', 'b', 'c']
    mics = np.array([[0.0, 0.0, 1.0], [0.5, 0.0, 1.0], [0.0, 0.6, 1.2]])
    settings = LikelihoodSettings(window='boxcar')
    ref = SpatialLikelihood(grid, FS, C, settings)
    fixed = SpatialLikelihood(grid, FS, C, settings, latencies={'c': 9 / FS})
    np.testing.assert_allclose(fixed.compute(late, ids, mics), ref.compute(frames, ids, mics), atol=1e-6)
    for (_, got), (_, want) in zip(fixed.last_pair_tables, ref.last_pair_tables):
        np.testing.assert_allclose(got, want, atol=1e-6)
    # without the latency the rolled packet gives another likelihood
    plain = SpatialLikelihood(grid, FS, C, settings).compute(late, ids, mics)
    assert np.max(np.abs(plain - ref.compute(frames, ids, mics))) > 0.05
    assert fixed.compute_direct(late, ids, mics, cells=np.arange(50)) == pytest.approx(
        ref.compute_direct(frames, ids, mics, cells=np.arange(50)), abs=1e-9)


def _array_config(latency=None):
    doc = yaml.safe_load(default_array_file().read_text(encoding='utf-8'))
    doc = copy.deepcopy(doc)
    if latency is not None:
        doc['microphones'][2]['latency'] = latency
    return parse_array_config(doc)


def _localize(config, latencies_true, seed=3):
    """Localize a simulated free-field source from 4 robot poses; return (estimate, true source) m."""
    rng = np.random.default_rng(seed)
    source = np.array([1.4, -0.9, 1.3])
    scene = AcousticScene(None, source, FS, rng.standard_normal(int(FS * 30)), sensor_noise_db=-20,
                          speed_of_sound=C, seed=seed)
    wireless = np.array([[1.5, 1.0, 0.8], [-1.0, 2.0, 0.5]])
    loc = SourceLocalizer.from_config(config)
    names = config.names
    offsets = {m.name: m.position for m in config.microphones if m.mount == 'robot'}
    margin = 128      # silence in front of the delayed channel, dropped (> 3 ms + the sinc half width)
    stamp, result = 0.0, None
    for base in ([0.0, 0.0, 0.0], [-1.0, 0.5, 0.0], [0.5, -1.5, 0.0], [-0.5, -0.5, 0.0]):
        mics = np.vstack([np.asarray(base) + offsets['robot_left'], np.asarray(base) + offsets['robot_right'],
                          wireless])
        known = {n: KnownMicrophone(n, i, mics[i], 0.005) for i, n in enumerate(names)}
        for _ in range(5):
            frames = scene.render(mics, stamp - margin / FS, N + margin)
            frames = delay_rows(frames, [latencies_true.get(n, 0.0) for n in names], FS)[:, margin:]
            result = loc.process_packet(frames, names, stamp, known)
            assert result.used
            stamp += N / FS
    return loc.sources()[0].centroid, source


def test_a_3ms_receiver_localizes_wrong_without_the_key_and_right_with_it():
    truth = {'wireless_a': 0.003}
    wrong, source = _localize(_array_config(), truth)
    right, _ = _localize(_array_config(0.003), truth)
    error_without = np.linalg.norm(wrong - source)
    error_with = np.linalg.norm(right - source)
    print(f'3 ms on wireless_a: error {error_without:.2f} m without latency key, {error_with:.3f} m with it')
    assert error_without > 0.5
    assert error_with < 0.15


def test_the_node_path_applies_and_reports_the_array_files_latencies():
    # the fusion node builds its localizer with from_config and its settings as overrides, then runs it
    # through PacketFusion, whose diagnostics list the latencies removed
    config = _array_config(0.003)
    loc = SourceLocalizer.from_config(config, likelihood=LikelihoodSettings(),
                                      refinement=RefinementSettings())
    assert loc.likelihood.latencies == {'wireless_a': 0.003}
    diag = Diagnostics('test')
    fusion = PacketFusion(loc, config, PoseBuffer(tolerance_s=0.05), threading.Condition(), diag,
                          lambda *a: None, lambda *a: None)
    fusion.sample_diagnostics()
    assert diag.values['channel latencies'] == 'wireless_a 3.000 ms'
    plain = PacketFusion(SourceLocalizer.from_config(_array_config()), config, PoseBuffer(tolerance_s=0.05),
                         threading.Condition(), diag, lambda *a: None, lambda *a: None)
    plain.sample_diagnostics()
    assert diag.values['channel latencies'] == 'none'
