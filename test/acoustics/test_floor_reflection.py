# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Floor-reflection evidence tells a source from its mirror image across a flat (coplanar) array."""

from types import SimpleNamespace

import numpy as np
import pytest

from dynarray_ros.acoustics.floor_reflection import EnergyCache, FloorReflection
from dynarray_ros.acoustics.source_extraction import ExtractionSettings
from dynarray_ros.acoustics.source_localization import SourceLocalizer
from dynarray_ros.acoustics.source_refinement import RefinementSettings
from dynarray_ros.acoustics.spatial_likelihood import SpatialLikelihood
from dynarray_ros.core.microphone import KnownMicrophone
from dynarray_ros.core.spatial_grid import GridSpec
from dynarray_ros.simulation.acoustic_simulator import AcousticScene
from dynarray_ros.simulation.room_acoustics import ShoeboxRoom
from dynarray_ros.simulation.source_signals import source_signal

FS = 11025.0
C = 343.0
N = 2048


def room_packets(source, mics, n_packets, seed, rt60=0.35):
    """Packets (n_packets, k, N) of a speech-like source in a 6 x 6 x 3 m shoebox room (floor at z = 0)."""
    rng = np.random.default_rng(seed)
    room = ShoeboxRoom(np.array([6.0, 6.0, 3.0]), rt60, speed_of_sound=C, seed=seed)
    sig = source_signal('speech', (n_packets + 2) * N / FS, FS, rng)
    scene = AcousticScene(room, source, FS, sig, ambient_noise_db=-20.0, speed_of_sound=C, seed=seed)
    frames = scene.render(mics, 0.0, n_packets * N)
    return frames.reshape(len(mics), n_packets, N).transpose(1, 0, 2)


# room coordinates: four microphones in the horizontal plane z = 1.2 m, so direct TDOAs cannot tell a
# source at height z from its mirror at 2.4 - z
MICS = np.array([[2.0, 2.2, 1.2], [4.1, 2.1, 1.2], [3.9, 4.0, 1.2], [2.2, 4.1, 1.2]])
IDS = [f'mic{i}' for i in range(4)]
GRID = GridSpec([0.5, 0.5, 0.0], [5.5, 5.5, 3.0], 0.1)


def mirror_of(p):
    return np.array([p[0], p[1], 2 * 1.2 - p[2]])


@pytest.mark.parametrize('source', [(3.4, 3.3, 1.75), (1.6, 4.5, 0.7)])
def test_floor_image_energy_is_larger_at_the_source_than_at_its_mirror(source):
    source = np.array(source)
    sl = SpatialLikelihood(GRID, FS, C)
    floor = FloorReflection(0.0, C)
    for frames in room_packets(source, MICS, 8, seed=31):
        sl.compute(frames, IDS, MICS)
        floor.add(sl.last_pair_tables)
    assert floor.n_geometries == 1 and floor.n_packets == 8       # one geometry: the tables are summed
    pos, direct_s, image_s = floor.refine(source + [0.03, -0.02, 0.02])
    _, direct_m, image_m = floor.refine(mirror_of(source) + [0.03, -0.02, 0.02])
    # the direct path is symmetric across the microphones' plane, the floor image is not
    assert abs(direct_s - direct_m) < 0.1 * direct_s
    # measured over 4 positions x 3 seeds: 0.14-0.28 higher at the source (ratios 1.4-2.4)
    assert image_s > image_m + 0.1
    assert np.linalg.norm(pos[:2] - source[:2]) <= 0.05


def test_localizer_orders_tied_mirror_clusters_by_floor_evidence():
    source = np.array([3.4, 3.3, 1.75])
    mirror = mirror_of(source)
    known = {n: KnownMicrophone(n, i, MICS[i], 0.0) for i, n in enumerate(IDS)}
    packets = room_packets(source, MICS, 8, seed=32)
    firsts = {}
    # (floor, refine): the mirror-tie rule, the refinement (which scores the floor image too), neither
    for floor, refine in ((True, False), (True, True), (False, False)):
        loc = SourceLocalizer(GRID, FS, C, extraction=ExtractionSettings(every_packet=False),
                              refinement=RefinementSettings(enabled=refine, floor_reflection=floor))
        for k, frames in enumerate(packets):
            loc.process_packet(frames, IDS, k * N / FS, known)
        # the direct-path evidence of a flat array: two equal blobs, the mirror's one cell larger so
        # that it leads by L_c
        lo = np.zeros(GRID.n_cells)
        for centre, extra in ((source, 0), (mirror, 1)):
            i = GRID.index_of(centre[None])[0]
            lo[i] = 10.0
            lo[i + 1:i + 2 + extra] = 9.5
        loc.evidence.log_odds[:] = lo
        clusters = loc.sources()
        firsts[floor, refine] = clusters[0].centroid
        if floor and not refine:
            assert len(loc.last_mirror_check['tied']) == 2
        if refine:
            assert len(clusters) == 2 and clusters[0].score > clusters[1].score
            assert clusters[0].margin > 0
    assert firsts[False, False][2] < 1.2          # by L_c the mirror leads
    assert np.linalg.norm(firsts[True, False] - source) < 0.1
    # the refined estimate is the point of largest energy in the source's cells: within a few cm
    assert np.linalg.norm(firsts[True, True] - source) < 0.06


def test_extend_combines_stores_as_one_store_of_all_packets():
    """Per-position stores combined by ``extend`` score like one store fed every packet (energies add)."""
    source = np.array([3.4, 3.3, 1.75])
    sl = SpatialLikelihood(GRID, FS, C)
    whole, parts = FloorReflection(0.0, C), []
    for k, shift in enumerate((0.0, 0.4)):
        mics = MICS + [shift, 0.0, 0.0]
        part = FloorReflection(0.0, C)
        for frames in room_packets(source, mics, 3, seed=40 + k):
            sl.compute(frames, IDS, mics)
            whole.add(sl.last_pair_tables)
            part.add(sl.last_pair_tables)
        parts.append(part)
    combined = FloorReflection(0.0, C)
    for part in parts:
        combined.extend(part)
    pts = source + np.random.default_rng(1).uniform(-0.3, 0.3, (50, 3))
    assert combined.n_geometries == whole.n_geometries == 2 and combined.n_packets == 6
    np.testing.assert_allclose(combined.energy(pts), whole.energy(pts), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(combined.energy(pts, image=True), whole.energy(pts, image=True), atol=1e-9)
    # the direct energy peaks at the source, above every point up to 0.3 m off it
    assert whole.energy(source[None])[0] > whole.energy(pts).max() > 0
    before = parts[0].energy(pts).copy()
    combined.energy(pts)
    np.testing.assert_array_equal(parts[0].energy(pts), before)
    with pytest.raises(TypeError, match='FloorReflection'):
        combined.extend(object())


def _random_store_packets(rng, n_geometries, packets_per_geometry=3, n_table=201):
    """Per-packet ``pair_tables`` lists: a robot's 3 microphones moved to ``n_geometries`` places."""
    out = []
    for _ in range(n_geometries):
        mics = rng.uniform([1, 1, 0.5], [4, 4, 1.5], size=(3, 3))
        lks = []
        for a, b in ((0, 1), (0, 2), (1, 2)):
            lks.append(SimpleNamespace(pos_a=mics[a].copy(), pos_b=mics[b].copy(),
                                       max_delay=np.linalg.norm(mics[b] - mics[a]) / C, n_table=n_table))
        for _ in range(packets_per_geometry):
            out.append([(lk, rng.random(n_table)) for lk in lks])
    return out


@pytest.mark.parametrize('image_weight', [0.5, None])
def test_energy_cache_matches_a_fresh_read_as_geometries_come_and_go(image_weight):
    """The cache patches frozen sums (added, dropped geometries) and reads the newest one fresh."""
    rng = np.random.default_rng(3)
    floor = FloorReflection(0.0, C, max_geometries=4)     # small: geometries get dropped
    cache = EnergyCache(image_weight)
    sets = {k: rng.uniform([0, 0, 0], [5, 5, 2.5], size=(27, 3)) for k in range(40)}
    for step, tables in enumerate(_random_store_packets(rng, 9)):
        floor.add(tables)
        cache.start(floor)
        keys = list(rng.choice(40, size=12, replace=False))   # some kept, some new, some forgotten
        pts, e = cache.energy(keys, lambda missing: [sets[k] for k in missing])
        np.testing.assert_array_equal(pts, np.concatenate([sets[k] for k in keys]))
        direct = floor.energy(pts)
        fresh = direct if image_weight is None else direct + image_weight * floor.energy(pts, image=True)
        np.testing.assert_allclose(e, fresh, rtol=1e-9, atol=1e-9, err_msg=f'packet {step}')
    assert cache.hits > 0 and cache.misses > 0
    floor.reset()
    cache.start(floor)
    _, e = cache.energy(keys, lambda missing: [sets[k] for k in missing])
    assert np.all(e == 0.0)


def test_energy_cache_refuses_misuse():
    with pytest.raises(ValueError, match='image_weight'):
        EnergyCache(0.0)
    with pytest.raises(RuntimeError, match='before start'):
        EnergyCache().energy([1], lambda missing: [np.zeros((1, 3))])
    with pytest.raises(TypeError, match='FloorReflection'):
        EnergyCache().start(object())
    cache = EnergyCache()
    cache.start(FloorReflection())
    with pytest.raises(ValueError, match='point sets for'):
        cache.energy([1, 2], lambda missing: [np.zeros((1, 3))])
