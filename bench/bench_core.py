# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Benchmark of the localisation core: time per packet, memory, and speed-up over per-cell GCC-PHAT.

Run from the repository root::

    python bench/bench_core.py            # full run
    python bench/bench_core.py --quick    # fewer packets and sampled cells

Cases (free-field broadband packets of 2048 samples at 11025 Hz, rendered before timing):
  (a) the paper's case: 6 x 6 x 3 m at 0.1 m cells, 4 microphones (6 pairs), target <= 2.5 ms and
      <= 2x the plain numpy gather below, with one thread;
  (b) stress case: 6 x 6 x 3 m at 0.05 m cells, 8 microphones (28 pairs), target <= 20 ms, <= 0.25x
      the plain numpy gather (with both cores), <= 60 ms while the robot drives, evidence update
      <= 2 ms, and peak memory <= 500 MB.
A packet's time is GCC-PHAT of all pairs + spatial likelihood + evidence update, measured around
``SourceLocalizer.process_packet`` with source extraction switched off (timed separately).  The
lookup build of the first packet is reported separately.  BLAS/OpenMP run one thread (set before
numpy is imported); the packets are timed with one likelihood gather thread (the default) and with
one per core (``LikelihoodSettings.gather_threads``, the same likelihood bit for bit).  CPU time is
the whole process's (every thread).

References measured in the same run, in blocks between blocks of timed packets (medians, so a busy
machine shifts them together with the figures): reading the case's cached lookups once (the memory
limit of the table design) and a plain numpy fancy-index gather ``table[index]`` of the same lookups (flat
uint16/uint32 indices, one per pair and cell); every per-packet figure is printed as a ratio to them.
The packets are timed back to back; the default path is also timed cache-cold, each packet right after
a numpy gather of the lookups (as after other work between two packets of a live node).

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
import math  # noqa: E402
from pathlib import Path  # noqa: E402
import resource  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import tracemalloc  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from machine_line import machine_line  # noqa: E402

from dynarray_ros.acoustics.gcc_phat import (band_bins, bin_omegas, channel_spectra,  # noqa: E402
                                             delay_table, direct_energy, gcc_phat_pairs, phat_cross_spectra)
from dynarray_ros.acoustics.likelihood_gather import MIN_THREAD_LOOKUPS  # noqa: E402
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


def reference_gathers(loc):
    """
    Time the references of the packet just processed by ``loc``: read once and numpy gather, wall and CPU.

    Returns (read wall, read CPU, gather wall, gather CPU) seconds.

    Read once: a reduction over the cached lookups' bytes (each byte read once, nothing written).
    Numpy gather: ``table[index]`` per pair with the cached flat index of every cell (uint16, or uint32 for
    tables beyond 65535 entries) into a float32 table of the pair's size.
    """
    entries = [e for e, _ in loc.likelihood.last_pair_tables]
    if getattr(loc, '_bench_tables', None) is None:
        loc._bench_tables = [np.zeros(e.n_table * e.n_levels, dtype=np.float32) for e in entries]
    # the index arrays' bytes as uint64 words (the few bytes beyond a whole word are left out)
    raw = [e.index.view(np.uint8)[:e.index.nbytes // 8 * 8].view(np.uint64) for e in entries]
    c0, t0 = time.process_time(), time.perf_counter()
    for r in raw:
        np.bitwise_or.reduce(r)
    read = (time.perf_counter() - t0, time.process_time() - c0)
    c0, t0 = time.process_time(), time.perf_counter()
    for table, entry in zip(loc._bench_tables, entries):
        table[entry.index]
    return read + (time.perf_counter() - t0, time.process_time() - c0)


#: packets timed back to back between two blocks of reference measurements: the references see the
#: same load as the packets (a busy machine shifts both), and neither evicts the other's working set
#: from the caches on every packet
REFERENCE_BLOCK = 10
#: untimed packets before the timed ones: they fill the caches and the scratch arrays the packets reuse
WARM_UP = 2


def time_packets(loc, packets, names, known, threads, refs=None, refs_from=None):
    """
    Median figures of ``packets[1:]`` through ``loc`` (``threads`` gather threads), after a warm-up.

    ``WARM_UP`` untimed packets go first.  With ``refs`` (a list) the two references are measured on the
    full-resolution lookups of ``refs_from`` (a localiser), ``REFERENCE_BLOCK`` times after every
    ``REFERENCE_BLOCK`` packets, and appended to it.
    """
    for k in range(1, 1 + WARM_UP):
        loc.process_packet(packets[k], names, k * N / FS, known)
    rows = []
    for k in range(1, len(packets)):
        c0 = time.process_time()
        t0 = time.perf_counter()
        r = loc.process_packet(packets[k], names, k * N / FS, known)
        rows.append((time.perf_counter() - t0, time.process_time() - c0,
                     r.stats['time_gcc_s'] + r.stats['time_lookup_s'], r.stats['time_gather_s'],
                     r.stats['time_update_s'], r.stats['refined_cells'] or 0))
        if refs is not None and (k % REFERENCE_BLOCK == 0 or k == len(packets) - 1):
            refs.extend(reference_gathers(refs_from) for _ in range(REFERENCE_BLOCK))
    a = np.array(rows)
    t = a[:, :5] * 1e3
    # the coarse-to-fine likelihood's block gather is its coarse SpatialLikelihood's
    used = getattr(loc.likelihood, 'coarse', loc.likelihood).gather_threads_used
    return {'wall': t[:, 0], 'cpu': t[:, 1], 'gcc': np.median(t[:, 2]), 'gather': np.median(t[:, 3]),
            'update': np.median(t[:, 4]), 'threads': threads, 'used': used,
            'refined': float(np.median(a[:, 5]))}


def cache_cold(loc, packets, names, known, refs_from):
    """
    Median wall ms of ``packets[1:]`` through ``loc``, each right after a numpy gather of lookups.

    The gather of ``refs_from``'s lookups evicts the packet's tables and lookups from the caches, as other
    work between two packets of a live node does.
    """
    times = []
    for k in range(1, len(packets)):
        reference_gathers(refs_from)
        t0 = time.perf_counter()
        loc.process_packet(packets[k], names, k * N / FS, known)
        times.append(time.perf_counter() - t0)
    return float(np.median(times)) * 1e3


def driving(loc, packets, names, known, mics, n_packets):
    """Median wall and CPU ms per packet while the robot's two microphones move 5 cm per packet."""
    wall, cpu = [], []
    for k in range(1, min(6, n_packets) + 1):
        shifted = dict(known)
        for j in (0, 1):
            shifted[names[j]] = KnownMicrophone(names[j], j, mics[j] + [0.05 * k, 0.0, 0.0], 0.005)
        c0 = time.process_time()
        t0 = time.perf_counter()
        loc.process_packet(packets[k], names, (n_packets + k) * N / FS, shifted)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return float(np.median(wall)) * 1e3, float(np.median(cpu)) * 1e3


def rebuild_passes(loc, mics):
    """Median CPU s of the moved pairs' lookups built in one shared pass and one pass per pair."""
    sl = getattr(loc.likelihood, 'coarse', loc.likelihood)     # coarse to fine: the blocks' lookups
    shift = [[0.3, 0.0, 0.0] if j < 2 else [0.0, 0.0, 0.0] for j in range(len(mics))]
    moved = [(mics[a] + shift[a], mics[b] + shift[b])
             for a in range(len(mics)) for b in range(a + 1, len(mics)) if a < 2]
    together, alone = [], []
    for _ in range(3):
        c0 = time.process_time()
        sl._build_lookups(moved)
        together.append(time.process_time() - c0)
        c0 = time.process_time()
        for req in moved:
            sl._build_lookups([req])
        alone.append(time.process_time() - c0)
    return len(moved), float(np.median(together)), float(np.median(alone))


def memory_peak(grid, packets, names, known):
    """Tracemalloc peak bytes of a fresh localiser's lookup build and three packets."""
    tracemalloc.start()
    loc_m = SourceLocalizer(grid, FS, C, extraction=ExtractionSettings(every_packet=False))
    for k in range(3):
        loc_m.process_packet(packets[k], names, k * N / FS, known)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return peak


def met(value, target):
    return 'MET' if value <= target else 'NOT MET'


def gather_bandwidth(full, gather_ms):
    """Return the line on what bounds the full-resolution gather: the lookup bytes it reads and their rate."""
    entries = [e for e, _ in full.likelihood.last_pair_tables]
    index_bytes = sum(e.index.nbytes for e in entries)
    table_bytes = sum(4 * e.n_levels * e.n_table for e in entries)
    rate = index_bytes / gather_ms / 1e6
    return (f'  full-resolution gather: reads {index_bytes / 1e6:.1f} MB of cached indices (2 bytes per cell '
            f'and pair, 4 for tables over 65 536 entries) once per packet: {rate:.1f} GB/s at the '
            'one-thread gather time, next to the machine line\'s copy bandwidth; its lookups land in '
            f'{table_bytes / 1e6:.2f} MB of stacked tables')


def timing_lines(label, t, refs_ms):
    """Print one path's per-packet lines (wall, CPU, breakdown) with the ratios to the references."""
    read_ms, read_cpu, numpy_ms, numpy_cpu = refs_ms
    med, cpu = float(np.median(t['wall'])), float(np.median(t['cpu']))
    p90 = np.percentile(t['wall'], 90)
    print(f'time per packet, {label}, {t["threads"]} gather thread{"s" if t["threads"] > 1 else ""}: median '
          f'wall {med:.2f} ms (p90 {p90:.2f}) = {med / numpy_ms:.2f}x numpy gather, {med / read_ms:.1f}x '
          f'read once; CPU {cpu:.2f} ms = {cpu / numpy_cpu:.2f}x numpy gather CPU')
    refined = f', {t["refined"]:.0f} cells refined' if t['refined'] else ''
    if t['used'] != t['threads']:
        refined += (f', on {t["used"]} thread: under {MIN_THREAD_LOOKUPS:,} lookups per thread '
                    '(likelihood_gather.MIN_THREAD_LOOKUPS)')
    print(f'  breakdown (median wall): gcc-phat + lookups {t["gcc"]:.2f} ms, likelihood gather '
          f'{t["gather"]:.2f} ms ({t["gather"] / numpy_ms:.2f}x numpy gather, {t["gather"] / read_ms:.1f}x '
          f'read once{refined}), evidence update {t["update"]:.2f} ms')


def print_timing(default, full, refs, targets, both_cores):
    """
    Print the per-packet lines of both paths (one and two gather threads), the ratios, the targets.

    ``default`` and ``full``: ``time_packets`` results for one thread and one per core; ``refs``: the
    reference tuples of ``reference_gathers``; ``both_cores``: the targets may be met with one gather
    thread per core (else with one thread).  Returns the median wall ms of the default path the targets
    are judged on.
    """
    refs_ms = tuple(float(np.median([r[i] for r in refs])) * 1e3 for i in range(4))
    read_ms, _, numpy_ms, numpy_cpu = refs_ms
    ms_target, ratio_target, update_target = targets
    print(f'references (same run, median of {len(refs)}, on the full-resolution lookups): reading them once '
          f'{read_ms:.2f} ms (CPU {refs_ms[1]:.2f}); plain numpy fancy-index gather of them {numpy_ms:.2f} '
          f'ms (CPU {numpy_cpu:.2f})')
    for label, runs in (('default', default), ('full resolution', full)):
        for t in runs:
            timing_lines(label, t, refs_ms)
    one, several = default
    best = min(float(np.median(one['wall'])), float(np.median(several['wall'])) if both_cores else math.inf)
    full_best = min(float(np.median(t['wall'])) for t in full)
    cpu_ratio = float(np.median(one['cpu'])) / numpy_cpu
    same = ' (the same path on this grid: the difference is the load)' if default[0]['refined'] == 0 else ''
    print(f'default vs full resolution (same run): {best:.2f} vs {full_best:.2f} ms = '
          f'{best / full_best:.2f}x{same}')
    print(f'targets: <= {ms_target:g} ms: {met(best, ms_target)} ({best:.2f} ms wall); <= {ratio_target:g}x '
          f'numpy gather: by wall {met(best / numpy_ms, ratio_target)} ({best / numpy_ms:.2f}x), by CPU (one '
          f'thread) {met(cpu_ratio, ratio_target)} ({cpu_ratio:.2f}x)'
          + (f'; evidence update <= {update_target:g} ms: {met(one["update"], update_target)} '
             f'({one["update"]:.2f} ms)' if update_target else ''))
    parts = {'gcc-phat + lookups': one['gcc'], 'likelihood gather': one['gather'],
             'evidence update': one['update']}
    top = max(parts, key=parts.get)
    print(f'what limits the default figure (one thread): {top} ({parts[top]:.2f} of '
          f'{float(np.median(one["wall"])):.2f} ms)')
    return best


def localizer(grid, full=False, threads=1):
    """Return a localiser as the node builds it (extraction on request); ``full``: full resolution."""
    settings = LikelihoodSettings(coarse_to_fine=not full, gather_threads=threads)
    return SourceLocalizer(grid, FS, C, likelihood=settings,
                           extraction=ExtractionSettings(every_packet=False))


def path_of(loc):
    """Describe what the localiser computes per packet."""
    sl = loc.likelihood
    if isinstance(sl, SpatialLikelihood):
        return 'full resolution (every cell and pair looked up)'
    return (f'coarse to fine ({sl.coarse_grid.n_cells} blocks of {sl.layout.children} cells at '
            f'{sl.coarse_grid.resolution:g} m, refined where the packet or the evidence is high)')


def timed_paths(grid, packets, names, known):
    """Time the default path and the full-resolution one, each with one and two gather threads."""
    out, refs = {}, []
    threads = os.cpu_count() or 1
    full = localizer(grid, full=True)
    first = full.process_packet(packets[0], names, 0.0, known)
    assert first.used, first.reason
    for label, is_full in (('default', False), ('full', True)):
        runs = []
        for n in (1, threads):
            loc = full if (is_full and n == 1) else localizer(grid, full=is_full, threads=n)
            if loc is not full:
                loc.process_packet(packets[0], names, 0.0, known)
            runs.append(time_packets(loc, packets, names, known, n, refs if label == 'default' and n == 1
                                     else None, full))
            if n == 1:
                out[label + '_loc'] = loc
            else:
                del loc
        out[label] = runs
    return out, refs


def run_case(label, grid, mics, n_packets, n_sample_cells, rng, targets, memory_target_mb=None,
             both_cores=False):
    names = [f'mic{i}' for i in range(len(mics))]
    known = {n: KnownMicrophone(n, i, mics[i], 0.005) for i, n in enumerate(names)}
    source = np.array([1.23, -0.77, 1.41])
    packets = render_packets(source, mics, n_packets + 1, rng)
    n_pairs = len(mics) * (len(mics) - 1) // 2
    print(f'\n=== case {label}: grid {grid.shape} = {grid.n_cells} cells at {grid.resolution:g} m, '
          f'{len(mics)} microphones ({n_pairs} pairs), {n_packets} timed packets ===')
    print(f'GridSpec.memory_bytes({n_pairs}) estimate (full-resolution lookups): '
          f'{grid.memory_bytes(n_pairs) / 1e6:.1f} MB')
    print(machine_line())

    rss0 = maxrss_mb()
    t0 = time.perf_counter()
    loc = localizer(grid)
    first = loc.process_packet(packets[0], names, 0.0, known)
    t_first = time.perf_counter() - t0
    assert first.used, first.reason
    del loc
    runs, refs = timed_paths(grid, packets, names, known)
    loc, full = runs['default_loc'], runs['full_loc']
    path = path_of(loc)
    t0 = time.perf_counter()
    clusters = loc.sources()
    t_extract = time.perf_counter() - t0
    full_clusters = full.sources()
    bandwidth = gather_bandwidth(full, runs['full'][0]['gather'])
    cold = cache_cold(loc, packets, names, known, full)
    del full, runs['full_loc']
    drive_wall, drive_cpu = driving(loc, packets, names, known, mics, n_packets)
    n_moved, together, alone = rebuild_passes(loc, mics)
    rss1 = maxrss_mb()
    del loc, runs['default_loc']
    peak = memory_peak(grid, packets, names, known)

    print(f'first packet (builds {first.stats["n_pairs"]} pair lookups): {t_first * 1e3:.1f} ms')
    print(f'per-packet path (default settings): {path}')
    best = print_timing(runs['default'], runs['full'], refs, targets[:3], both_cores)
    print(f'  cache-cold (default, one thread, each packet right after a numpy gather of the lookups): '
          f'median wall {cold:.2f} ms ({met(cold, targets[0])} against <= {targets[0]:g} ms)')
    print(bandwidth)
    print(f'  source extraction (not part of the per-packet target): {t_extract * 1e3:.2f} ms')
    drive_line = (f'  while the robot drives (its 2 microphones move 5 cm per packet, {2 * len(mics) - 3} '
                  f'pair lookups rebuilt per packet): median wall {drive_wall:.1f} ms, CPU '
                  f'{drive_cpu:.1f} ms')
    if targets[3]:
        drive_line += f' (target <= {targets[3]:g} ms: {met(drive_wall, targets[3])})'
    print(drive_line)
    print(f'    of which the {n_moved} lookups themselves: median CPU {together * 1e3:.1f} ms built '
          f'together, {alone * 1e3:.1f} ms one pair at a time ({alone / together:.2f}x)')
    print(f'  real-time factor: a packet lasts {N / FS * 1e3:.0f} ms -> {N / FS * 1e3 / best:.0f}x real time')
    mem_line = (f'memory: tracemalloc peak (numpy + Python allocations) of localiser build + 3 packets '
                f'{peak / 1e6:.1f} MB; process ru_maxrss {rss0:.0f} -> {rss1:.0f} MB over the timing run '
                '(includes the interpreter, libraries, the rendered packets and the full-resolution path)')
    if memory_target_mb is not None:
        mem_line += f'; target peak <= {memory_target_mb} MB: {met(peak / 1e6, memory_target_mb)}'
    print(mem_line)
    for name, found in (('default', clusters), ('full resolution', full_clusters)):
        if found:
            print(f'(single robot pose, free field) {name}: best cluster '
                  f'{np.round(found[0].centroid, 3).tolist()} vs source {source.tolist()}: error '
                  f'{np.linalg.norm(found[0].centroid - source):.3f} m')
    direct_comparison(grid, mics, names, packets[-1], n_sample_cells, n_packets, rng,
                      float(np.median(runs['default'][0]['cpu'])) / 1e3)
    return best


def direct_comparison(grid, mics, names, frames, n_sample_cells, n_packets, rng, cpu_med):
    """Time the paper's direct per-cell evaluation on a sample of cells (same packet and weights)."""
    n_pairs = len(mics) * (len(mics) - 1) // 2
    sample = rng.choice(grid.n_cells, n_sample_cells, replace=False)
    sigmas = np.full(len(mics), 0.005)
    centre = SpatialLikelihood(grid, FS, C, LikelihoodSettings(cell_response='center'))
    centre.compute(frames, names, mics, sigmas)
    t_centre = []
    for _ in range(max(3, n_packets // 3)):
        c0 = time.process_time()
        fast = centre.compute(frames, names, mics, sigmas)
        t_centre.append(time.process_time() - c0)
    c0 = time.process_time()
    t0 = time.perf_counter()
    direct = centre.compute_direct(frames, names, mics, sigmas, cells=sample)
    t_direct_wall = time.perf_counter() - t0
    t_direct = time.process_time() - c0
    per_packet_direct = t_direct * grid.n_cells / n_sample_cells
    diff = np.abs(fast[sample] - direct)
    scale = np.max(np.abs(direct))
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
    print(f'dynarray_ros core benchmark (numpy {np.__version__}{", --quick" if args.quick else ""})')
    print(machine_line())
    gcc_accuracy(rng)
    robot = [np.array([0.0, 0.15, 1.2]), np.array([0.0, -0.15, 1.2])]
    mics_a = np.array(robot + [[1.8, 1.2, 0.9], [-1.5, 2.1, 0.4]])
    grid_a = GridSpec([-3.0, -3.0, 0.0], [3.0, 3.0, 3.0], 0.1)
    run_case('(a)', grid_a, mics_a, n_packets, n_sample, rng, (2.5, 2.0, None, None))
    mics_b = np.array(robot + [[1.8, 1.2, 0.9], [-1.5, 2.1, 0.4], [2.4, -2.2, 1.7], [-2.6, -1.9, 0.8],
                               [0.7, 2.6, 2.3], [-0.4, -2.7, 2.6]])
    grid_b = GridSpec([-3.0, -3.0, 0.0], [3.0, 3.0, 3.0], 0.05)
    run_case('(b)', grid_b, mics_b, max(5, n_packets // 2), n_sample, rng, (20.0, 0.25, 2.0, 60.0),
             memory_target_mb=500, both_cores=True)


if __name__ == '__main__':
    main()
