# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Benchmark of the localisation core: time per packet, memory, and speed-up over per-cell GCC-PHAT.

Run from the repository root::

    python bench/bench_core.py            # full run
    python bench/bench_core.py --quick    # fewer packets and sampled cells

Cases (free-field broadband packets of 2048 samples at 11025 Hz, rendered before timing):
  (a) the paper's case: 6 x 6 x 3 m at 0.1 m cells, 4 microphones (6 pairs), target <= 4 ms;
  (b) stress case: 6 x 6 x 3 m at 0.05 m cells, 8 microphones (28 pairs), target <= 60 ms and
      peak memory <= 500 MB.
A packet's time is GCC-PHAT of all pairs + spatial likelihood + evidence update, measured around
``SourceLocalizer.process_packet`` with source extraction switched off (timed separately).  The
lookup build of the first packet is reported separately.  Everything runs on one thread: BLAS/OpenMP
thread counts are set to 1 before numpy is imported, and no code here starts threads.

Speed-up: the paper's baseline evaluates, for every cell and pair, the GCC-PHAT sum over all
frequency bins at the cell's exact delay.  It is timed on a random sample of cells in the same run
and extrapolated linearly to the whole grid; the ratio to the measured median time per packet is
printed, together with the largest difference between the fast (table) likelihood and the direct
one on the sampled cells.
"""

import os

for _var in ('OMP_NUM_THREADS', 'OPENBLAS_NUM_THREADS', 'MKL_NUM_THREADS', 'NUMEXPR_NUM_THREADS'):
    os.environ[_var] = '1'

import argparse  # noqa: E402
from pathlib import Path  # noqa: E402
import resource  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import tracemalloc  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dynarray_ros.acoustics.gcc_phat import (band_bins, bin_omegas, channel_spectra,  # noqa: E402
                                             delay_table, direct_energy, gcc_phat_pairs, phat_cross_spectra)
from dynarray_ros.acoustics.source_extraction import ExtractionSettings  # noqa: E402
from dynarray_ros.acoustics.source_localization import SourceLocalizer  # noqa: E402
from dynarray_ros.acoustics.spatial_likelihood import LikelihoodSettings, SpatialLikelihood  # noqa: E402
from dynarray_ros.core.microphone import KnownMicrophone  # noqa: E402
from dynarray_ros.core.spatial_grid import GridSpec  # noqa: E402

FS = 11025.0
C = 343.0
N = 2048


def render_packets(source, mics, n_packets, rng):
    """Free-field packets (n_packets, n_mics, N): broadband noise, exact delays, 1/r, 10 dB sensor noise."""
    total = (n_packets + 2) * N
    spec = np.fft.rfft(rng.normal(size=total))
    f = np.fft.rfftfreq(total, 1.0 / FS)
    sig = []
    for m in mics:
        r = np.linalg.norm(source - m)
        sig.append(np.fft.irfft(spec * np.exp(-2j * np.pi * f * r / C), total) / r)
    sig = np.array(sig)
    sig += 10 ** (-10 / 20) * sig.std(axis=1, keepdims=True) * rng.normal(size=sig.shape)
    return np.stack([sig[:, (k + 1) * N:(k + 2) * N] for k in range(n_packets)])


def maxrss_mb():
    """Peak resident set size of this process so far, MB (Linux reports ru_maxrss in KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def run_case(label, grid, mics, n_packets, n_sample_cells, rng, target_ms, memory_target_mb=None):
    names = [f'mic{i}' for i in range(len(mics))]
    known = {n: KnownMicrophone(n, i, mics[i], 0.005) for i, n in enumerate(names)}
    source = np.array([1.23, -0.77, 1.41])
    packets = render_packets(source, mics, n_packets + 1, rng)
    n_pairs = len(mics) * (len(mics) - 1) // 2
    print(f'\n=== case {label}: grid {grid.shape} = {grid.n_cells} cells at {grid.resolution:g} m, '
          f'{len(mics)} microphones ({n_pairs} pairs), {n_packets} timed packets ===')
    print(f'GridSpec.memory_bytes({n_pairs}) estimate: {grid.memory_bytes(n_pairs) / 1e6:.1f} MB')
    print(f'machine load average (1 min) before the case: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores')

    # timing run (no tracemalloc: it slows every allocation)
    rss0 = maxrss_mb()
    t0 = time.perf_counter()
    loc = SourceLocalizer(grid, FS, C, extraction=ExtractionSettings(every_packet=False))
    first = loc.process_packet(packets[0], names, 0.0, known)
    t_first = time.perf_counter() - t0
    assert first.used, first.reason
    wall, cpu, gcc, gather, update = [], [], [], [], []
    for k in range(1, n_packets + 1):
        c0 = time.thread_time()
        t0 = time.perf_counter()
        r = loc.process_packet(packets[k], names, k * N / FS, known)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)
        gcc.append(r.stats['time_gcc_s'] + r.stats['time_lookup_s'])
        gather.append(r.stats['time_gather_s'])
        update.append(r.stats['time_update_s'])
    t0 = time.perf_counter()
    clusters = loc.sources()
    t_extract = time.perf_counter() - t0
    # a driving robot: its two microphones move 5 cm per packet, so their pairs are rebuilt each time
    moving = []
    for k in range(1, min(6, n_packets) + 1):
        shifted = dict(known)
        for j in (0, 1):
            shifted[names[j]] = KnownMicrophone(names[j], j, mics[j] + [0.05 * k, 0.0, 0.0], 0.005)
        c0 = time.thread_time()
        loc.process_packet(packets[k], names, (n_packets + k) * N / FS, shifted)
        moving.append(time.thread_time() - c0)
    rebuilt = 2 * len(mics) - 3
    # the rebuild itself: the moved pairs' lookups in one shared pass (what process_packet does) against
    # one pass per pair, the same indices either way (test_spatial_likelihood)
    sl = loc.likelihood
    shift = [[0.3, 0.0, 0.0] if j < 2 else [0.0, 0.0, 0.0] for j in range(len(mics))]
    moved = [(mics[a] + shift[a], mics[b] + shift[b])
             for a in range(len(mics)) for b in range(a + 1, len(mics)) if a < 2]
    together, alone = [], []
    for _ in range(3):
        c0 = time.thread_time()
        sl._build_lookups(moved)
        together.append(time.thread_time() - c0)
        c0 = time.thread_time()
        for req in moved:
            sl._build_lookups([req])
        alone.append(time.thread_time() - c0)
    rss1 = maxrss_mb()
    del loc
    # memory run: a fresh localiser, its lookup build and a few packets under tracemalloc
    tracemalloc.start()
    loc_m = SourceLocalizer(grid, FS, C, extraction=ExtractionSettings(every_packet=False))
    for k in range(3):
        loc_m.process_packet(packets[k], names, k * N / FS, known)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    del loc_m

    ms = np.array(wall) * 1e3
    cpu_ms = np.array(cpu) * 1e3
    med = float(np.median(ms))
    print(f'first packet (builds {first.stats["n_pairs"]} pair lookups): {t_first * 1e3:.1f} ms')
    print(f'time per packet (wall): median {med:.2f} ms, p90 {np.percentile(ms, 90):.2f} ms  '
          f'(target <= {target_ms:g} ms: {"MET" if med <= target_ms else "NOT MET"})')
    print(f'CPU time of this thread per packet: median {np.median(cpu_ms):.2f} ms, p90 '
          f'{np.percentile(cpu_ms, 90):.2f} ms (wall above CPU = waiting for a core on a busy machine)')
    print(f'  breakdown (median wall): gcc-phat {np.median(gcc) * 1e3:.2f} ms, '
          f'likelihood gather {np.median(gather) * 1e3:.2f} ms, '
          f'evidence update {np.median(update) * 1e3:.2f} ms')
    print(f'  source extraction (not part of the per-packet target): {t_extract * 1e3:.2f} ms')
    print(f'  while the robot drives (its 2 microphones move 5 cm per packet, {rebuilt} pair lookups rebuilt '
          f'per packet): median CPU {np.median(moving) * 1e3:.1f} ms per packet')
    print(f'    of which the {len(moved)} lookups themselves: median CPU {np.median(together) * 1e3:.1f} ms '
          f'built together, {np.median(alone) * 1e3:.1f} ms one pair at a time '
          f'({np.median(alone) / np.median(together):.2f}x)')
    print(f'  real-time factor: a packet lasts {N / FS * 1e3:.0f} ms -> {N / FS * 1e3 / med:.0f}x real time')
    mem_line = (f'memory: tracemalloc peak (numpy + Python allocations) of localiser build + 3 packets '
                f'{peak / 1e6:.1f} MB; process ru_maxrss {rss0:.0f} -> {rss1:.0f} MB over the timing run '
                '(includes the interpreter, libraries and the rendered packets)')
    if memory_target_mb is not None:
        met = 'MET' if peak / 1e6 <= memory_target_mb else 'NOT MET'
        mem_line += f'; target peak <= {memory_target_mb} MB: {met}'
    print(mem_line)
    if clusters:
        print(f'(single robot pose, free field) best cluster {np.round(clusters[0].centroid, 3).tolist()} vs '
              f'source {source.tolist()}: error {np.linalg.norm(clusters[0].centroid - source):.3f} m')

    # the paper's direct per-cell evaluation on a sample of cells, same packet and weights
    sample = rng.choice(grid.n_cells, n_sample_cells, replace=False)
    sigmas = np.full(len(mics), 0.005)
    frames = packets[-1]
    centre = SpatialLikelihood(grid, FS, C, LikelihoodSettings(cell_response='center'))
    centre.compute(frames, names, mics, sigmas)
    t_centre = []
    for _ in range(max(3, n_packets // 3)):
        c0 = time.thread_time()
        fast = centre.compute(frames, names, mics, sigmas)
        t_centre.append(time.thread_time() - c0)
    c0 = time.thread_time()
    t0 = time.perf_counter()
    direct = centre.compute_direct(frames, names, mics, sigmas, cells=sample)
    t_direct_wall = time.perf_counter() - t0
    t_direct = time.thread_time() - c0
    per_packet_direct = t_direct * grid.n_cells / n_sample_cells
    diff = np.abs(fast[sample] - direct)
    scale = np.max(np.abs(direct))
    cpu_med = float(np.median(cpu_ms)) / 1e3
    print(f'direct per-cell GCC-PHAT (paper baseline, {n_sample_cells} sampled cells x {n_pairs} pairs x '
          f'{band_bins(N, FS).size} bins): CPU {t_direct * 1e3:.0f} ms (wall {t_direct_wall * 1e3:.0f} ms) '
          f'-> extrapolated to all cells {per_packet_direct:.1f} s CPU per packet')
    print(f'speed-up (CPU time, same run) of the table pipeline over the direct per-cell evaluation: '
          f'{per_packet_direct / cpu_med:.0f}x against the full per-packet pipeline; '
          f'{per_packet_direct / np.median(t_centre):.0f}x for the centre-sampled likelihood alone '
          f'({np.median(t_centre) * 1e3:.2f} ms CPU)')
    print('fast (centre-sampled, nearest table entry) vs direct likelihood on sampled cells: max abs diff '
          f'{diff.max():.2e}, max relative diff {diff.max() / scale:.2e} (of max |direct| {scale:.3f}), '
          f'mean abs diff {diff.mean():.2e}')
    return med


def gcc_accuracy(rng):
    """Largest difference between the chirp-z delay table and the direct sum over frequencies."""
    frames = rng.normal(size=(2, N))
    worst = 0.0
    for max_delay, n_delays in ((0.3 / C, 2000), (6.0 / C, 2000), (8.5 / C, 6000)):
        e, d = gcc_phat_pairs(frames, FS, [[0, 1]], [max_delay], n_delays)
        bins = band_bins(N, FS)
        cross = phat_cross_spectra(channel_spectra(frames), [[0, 1]], bins)[0]
        ref = direct_energy(cross, bin_omegas(bins, N, FS), delay_table(max_delay, n_delays))
        worst = max(worst, float(np.max(np.abs(e[0] - ref))))
    print(f'GCC-PHAT delay table (chirp-z) vs direct sum over frequencies: max abs diff {worst:.1e} '
          '(energies are normalised to [-1, 1])')


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--quick', action='store_true', help='fewer packets and sampled cells')
    args = parser.parse_args(argv)
    n_packets = 8 if args.quick else 40
    n_sample = 500 if args.quick else 2000
    rng = np.random.default_rng(2026)
    print(f'dynarray_ros core benchmark (numpy {np.__version__}, single thread, {os.cpu_count()} cores on '
          f'this machine{", --quick" if args.quick else ""})')
    gcc_accuracy(rng)
    robot = [np.array([0.0, 0.15, 1.2]), np.array([0.0, -0.15, 1.2])]
    mics_a = np.array(robot + [[1.8, 1.2, 0.9], [-1.5, 2.1, 0.4]])
    grid_a = GridSpec([-3.0, -3.0, 0.0], [3.0, 3.0, 3.0], 0.1)
    run_case('(a)', grid_a, mics_a, n_packets, n_sample, rng, 4.0)
    mics_b = np.array(robot + [[1.8, 1.2, 0.9], [-1.5, 2.1, 0.4], [2.4, -2.2, 1.7], [-2.6, -1.9, 0.8],
                               [0.7, 2.6, 2.3], [-0.4, -2.7, 2.6]])
    grid_b = GridSpec([-3.0, -3.0, 0.0], [3.0, 3.0, 3.0], 0.05)
    run_case('(b)', grid_b, mics_b, max(5, n_packets // 2), n_sample, rng, 60.0, memory_target_mb=500)


if __name__ == '__main__':
    main()
