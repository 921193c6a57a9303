# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The same packets and grid through dynarray_ros and two public libraries: time per packet and error.

Run from the repository root::

    python bench/bench_peers.py                 # installs acoular and pyroomacoustics when missing
    python bench/bench_peers.py --sources 1 --packets 1 --no-install

The scene is ``bench_core``'s case (a): free-field broadband packets of 2048 samples at 11025 Hz with
10 dB sensor noise, 4 microphones (the robot's pair 0.3 m apart plus two others, not coplanar), the grid
6 x 6 x 3 m at 0.1 m cells (108 000 cells), one robot pose; sources drawn at random inside the grid.
Every method gets the same packets and the same frequency band (every FFT bin above DC):

* dynarray_ros: ``SourceLocalizer`` (GCC-PHAT table likelihood + evidence grid); the error is that of
  the best source after the packets (refined, as the node publishes it).
* acoular ``BeamformerBase`` with ``steer_type='true location'`` on the same grid points (an
  ``ImportGrid`` of the cell centres), Hann window, one block per packet, diagonal removed; the maps of
  the packets' frequencies are summed and the best cell is the estimate.  Its numba kernels are compiled
  on a small grid before the timing.
* pyroomacoustics SRP-PHAT (``doa.algorithms['SRP']``), where it applies: it estimates a direction of
  arrival (far-field plane waves, on a sphere of directions), not a point, so it is compared by the angle
  from the array centre to the source; the other methods' points are turned into the same angle.  The
  scene's sources are within 3 m of an array 3.6 m across, outside its far-field model, so the bench
  also prints its error for a source 37 m away, where the model holds (a check that it is used right).
  Its ``mode='near'`` gave the same directions as far field here, so it is not shown.

The peers' dependencies are bench-only: the bench installs them into the running interpreter with pip
when they are missing (``--no-install`` refuses instead); dynarray_ros never imports them.
"""

import os

for _var in ('OMP_NUM_THREADS', 'OPENBLAS_NUM_THREADS', 'MKL_NUM_THREADS', 'NUMEXPR_NUM_THREADS'):
    os.environ[_var] = '1'

import argparse  # noqa: E402
import importlib  # noqa: E402
import importlib.util  # noqa: E402
from pathlib import Path  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from bench_core import C, FS, N, render_packets  # noqa: E402
from machine_line import machine_line  # noqa: E402

from dynarray_ros.acoustics.source_extraction import ExtractionSettings  # noqa: E402
from dynarray_ros.acoustics.source_localization import SourceLocalizer  # noqa: E402
from dynarray_ros.core.microphone import KnownMicrophone  # noqa: E402
from dynarray_ros.core.spatial_grid import GridSpec  # noqa: E402

#: the peers, as (import name, pip requirement)
PEERS = (('acoular', 'acoular'), ('pyroomacoustics', 'pyroomacoustics'))
MICS = np.array([[0.0, 0.15, 1.2], [0.0, -0.15, 1.2], [1.8, 1.2, 0.9], [-1.5, 2.1, 0.4]])
GRID = GridSpec([-3.0, -3.0, 0.0], [3.0, 3.0, 3.0], 0.1)
# directions of the SRP-PHAT sphere (pyroomacoustics' n_grid): about 1.1 degrees apart
SRP_DIRECTIONS = 30000
# sources are drawn at least this far (m) inside the grid's faces
SOURCE_MARGIN = 0.5


def peer_modules(install):
    """Import the peers, installing the missing ones with pip first when ``install``; returns the modules."""
    missing = [req for name, req in PEERS if importlib.util.find_spec(name) is None]
    if missing:
        if not install:
            sys.exit(f'missing bench-only packages {missing}: pip install {" ".join(missing)} (or drop '
                     '--no-install)')
        print(f'installing the bench-only packages {missing} with pip (never dependencies of dynarray_ros)')
        subprocess.run([sys.executable, '-m', 'pip', 'install', '--quiet'] + missing, check=True)
    return [importlib.import_module(name) for name, _ in PEERS]


def angle_deg(point, source, centre):
    """Angle (degrees) between the directions from ``centre`` to ``point`` and to ``source``."""
    u = (point - centre) / np.linalg.norm(point - centre)
    v = (source - centre) / np.linalg.norm(source - centre)
    return float(np.degrees(np.arccos(np.clip(u @ v, -1.0, 1.0))))


def ours(packets):
    """dynarray_ros on ``packets`` (k, n_mics, N): (median s per packet, best source (3,) m)."""
    names = [f'mic{i}' for i in range(len(MICS))]
    known = {n: KnownMicrophone(n, i, MICS[i], 0.005) for i, n in enumerate(names)}
    loc = SourceLocalizer(GRID, FS, C, extraction=ExtractionSettings(every_packet=False))
    loc.process_packet(packets[0], names, 0.0, known)      # builds the lookups (not timed), then reset
    loc.reset()
    times = []
    for k, frames in enumerate(packets):
        t0 = time.perf_counter()
        loc.process_packet(frames, names, k * N / FS, known)
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), loc.sources()[0].centroid


def acoular_map(ac, frames, grid_points):
    """Acoular's beamforming map (n_points,) of one packet, summed over every bin above DC."""
    ts = ac.TimeSamples(data=np.ascontiguousarray(frames.T), sample_freq=FS)
    ps = ac.PowerSpectra(source=ts, block_size=N, window='Hanning', cached=False)
    steer = ac.SteeringVector(grid=ac.ImportGrid(pos=np.ascontiguousarray(grid_points.T)),
                              mics=ac.MicGeom(pos_total=np.ascontiguousarray(MICS.T)),
                              steer_type='true location', env=ac.Environment(c=C))
    bf = ac.BeamformerBase(freq_data=ps, steer=steer, r_diag=True, cached=False)
    return np.asarray(bf.result[1:N // 2 + 1]).sum(axis=0)


def acoular_run(ac, packets):
    """Acoular on ``packets``: (median s per packet, best cell centre (3,) m of the summed maps)."""
    ac.config.global_caching = 'none'
    acoular_map(ac, packets[0], GRID.centers()[:64])      # compiles its kernels (not timed)
    total, times = None, []
    centres = GRID.centers()
    for frames in packets:
        t0 = time.perf_counter()
        m = acoular_map(ac, frames, centres)
        times.append(time.perf_counter() - t0)
        total = m if total is None else total + m
    return float(np.median(times)), centres[int(np.argmax(total))]


def srp_run(pra, packets):
    """Run pyroomacoustics SRP-PHAT on ``packets``: (s per packet, estimated direction (3,) unit vector)."""
    doa = pra.doa.algorithms['SRP'](L=np.ascontiguousarray(MICS.T), fs=FS, nfft=N, c=C, num_src=1, dim=3,
                                    n_grid=SRP_DIRECTIONS)
    window = np.hanning(N)
    spectra = np.stack([np.fft.rfft(f * window, axis=-1) for f in packets], axis=-1)  # (mics, bins, packets)
    t0 = time.perf_counter()
    doa.locate_sources(spectra, freq_bins=np.arange(1, N // 2 + 1))
    per_packet = (time.perf_counter() - t0) / len(packets)
    az, co = float(doa.azimuth_recon[0]), float(doa.colatitude_recon[0])
    return per_packet, np.array([np.cos(az) * np.sin(co), np.sin(az) * np.sin(co), np.cos(co)])


def srp_far_check(pra, rng, n_packets):
    """SRP-PHAT's angle error (degrees) for a source 37 m away, where its far-field model holds."""
    centre = MICS.mean(axis=0)
    source = centre + np.array([30.0, 20.0, 8.0])
    _, u = srp_run(pra, render_packets(source, MICS, n_packets, rng))
    return angle_deg(centre + u, source, centre)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    ap.add_argument('--sources', type=int, default=2, help='random source positions (default 2)')
    ap.add_argument('--packets', type=int, default=2, help='packets per source (default 2)')
    ap.add_argument('--no-install', action='store_true', help='refuse instead of installing missing peers')
    args = ap.parse_args(argv)
    print(machine_line())
    ac, pra = peer_modules(not args.no_install)
    print(f'acoular {ac.__version__}, pyroomacoustics {pra.__version__}, numpy {np.__version__}; grid '
          f'{GRID.shape} = {GRID.n_cells} cells at {GRID.resolution:g} m, {len(MICS)} microphones, '
          f'{args.packets} packets per source, band: every bin above DC (1..{N // 2})')
    rng = np.random.default_rng(2026)
    centre = MICS.mean(axis=0)
    rows = {'dynarray_ros': [], 'acoular BeamformerBase': [], 'pyroomacoustics SRP-PHAT (far field)': []}
    for s in range(args.sources):
        source = rng.uniform(GRID.min + SOURCE_MARGIN, GRID.max - SOURCE_MARGIN)
        packets = render_packets(source, MICS, args.packets, rng)
        t, point = ours(packets)
        rows['dynarray_ros'].append((t, np.linalg.norm(point - source), angle_deg(point, source, centre)))
        t, point = acoular_run(ac, packets)
        rows['acoular BeamformerBase'].append((t, np.linalg.norm(point - source),
                                               angle_deg(point, source, centre)))
        t, u = srp_run(pra, packets)
        srp_angle = angle_deg(centre + u, source, centre)
        rows['pyroomacoustics SRP-PHAT (far field)'].append((t, float('nan'), srp_angle))
        print(f'source {s}: {np.round(source, 2).tolist()} ({np.linalg.norm(source - centre):.2f} m from the '
              'array centre) -> ' + '; '.join(f'{k}: {v[-1][1]:.3f} m, {v[-1][2]:.1f} deg'
                                              for k, v in rows.items()))
    ours_t = float(np.median([r[0] for r in rows['dynarray_ros']]))
    print(f'\n{"method":42s} {"s per packet":>12s} {"x ours":>9s} {"3D error m":>11s} {"angle deg":>10s}')
    for key, values in rows.items():
        v = np.array(values)
        print(f'{key:42s} {np.median(v[:, 0]):12.4f} {np.median(v[:, 0]) / ours_t:9.0f} '
              f'{np.nanmean(v[:, 1]) if np.isfinite(v[:, 1]).any() else float("nan"):11.3f} '
              f'{np.mean(v[:, 2]):10.1f}')
    print('(medians of the per-source times, means of the errors; SRP-PHAT gives a direction only)')
    print(f'SRP-PHAT check where its far-field model holds (a source 37 m away): angle error '
          f'{srp_far_check(pra, rng, args.packets):.1f} deg')


if __name__ == '__main__':
    main()
