# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
``evaluate``: run the paper's experiments in simulation and write tables and figures.

ROS-free (it lives with the executables; it drives the core in ``dynarray_ros.evaluation``: the trials of
``hand_trials`` and ``discovery_trials``, their ``trial_statistics``, and ``error_analysis``). Experiment A
(two hand-moved wireless microphones: Table 1 and Figure 5), experiment B (robot + discovered wireless
microphones) and Figure 3 (acceptable microphone position error) are split into independent trials run by
``--workers`` processes; one line per finished trial with the elapsed time and an ETA. Writes to
``--output``: ``results.md`` (tables beside the paper's numbers), ``table1.csv``, ``experiment_b.csv``,
``experiment_b_trials.csv``, ``figure3.csv``, ``figure3.png``, ``figure5.png``, ``experiment_b.png`` and
``summary.json``.

``--full`` (default): 8 A trials, 10 B trials, the full Figure 3 check. ``--quick``: 2 A trials, 3 B
trials, 4 Figure 3 points (for CI).
"""

import argparse
import csv
import json
import math
import multiprocessing
import os
from pathlib import Path
import sys
import time

import numpy as np

from dynarray_ros.evaluation.hand_trials import COMBINATION_SIZES
from dynarray_ros.evaluation.sound_levels import Levels
from dynarray_ros.evaluation.trial_statistics import summarize_discovery, summarize_hand, threshold_curves

PAPER_TABLE1 = {3: (0.26, 0.36), 4: (0.20, 0.27), 5: (0.18, 0.24)}        # positions -> (2D, 3D) m
TARGET_TABLE1 = {3: (0.18, 0.25), 4: (0.14, 0.18), 5: (0.12, 0.15)}
PAPER_B = {'wireless': 0.25, 'robot_only': 0.53}
TARGET_B = 0.15

# rough CPU seconds of one task, for the ETA before measurements come in
COST = {'A': 30.0, 'B': 12.0, 'F3': 1.5}

_config = None
_source_reference = 'microphones'
_floor_reflection = None
_stop_turns = None


def _init_worker(array_file, source_reference='microphones', floor_reflection=None, stop_turns=None):
    global _config, _source_reference, _floor_reflection, _stop_turns
    from dynarray_ros.core.array_config import load_array_config
    _config = load_array_config(array_file)
    _source_reference = source_reference
    _floor_reflection = floor_reflection
    _stop_turns = stop_turns


def _run_task(task):
    """Run one task in a worker: ('A', seed) | ('B', seed) | ('F3', (theta_deg, baseline_m))."""
    from dynarray_ros.evaluation import error_analysis
    from dynarray_ros.acoustics.stop_turns import StopTurns
    from dynarray_ros.evaluation.discovery_trials import (make_discovery_trial, run_discovery_trial,
                                                          turning_trial)
    from dynarray_ros.evaluation.experiments import CameraRig
    from dynarray_ros.evaluation.hand_trials import make_hand_trial, run_hand_trial
    kind, arg = task
    t0 = time.perf_counter()
    if kind == 'A':
        trial = make_hand_trial(arg, _config)
        levels = Levels(ego_dba=None, source_reference=_source_reference)
        res = run_hand_trial(trial, _config, levels=levels, floor_reflection=_floor_reflection)
    elif kind == 'B':
        rig = CameraRig(_config, seed=arg)
        trial = make_discovery_trial(arg, _config, rig=rig)
        if _stop_turns is not None:
            trial = turning_trial(trial, StopTurns(_stop_turns), rig)
        levels = Levels(source_reference=_source_reference)
        res = run_discovery_trial(trial, _config, levels=levels, floor_reflection=_floor_reflection)
    elif kind == 'F3':
        theta_deg, d = arg
        sim = error_analysis.simulated_max_error(math.radians(theta_deg), d,
                                                 seed=int(theta_deg * 10 + d * 100))
        res = {'theta_deg': theta_deg, 'baseline_m': d, 'simulated_max_error_m': sim,
               'closed_form_m': float(error_analysis.max_position_error(math.radians(theta_deg), d))}
    else:
        raise ValueError(f'unknown task {kind!r}')
    return task, res, time.perf_counter() - t0


def _fmt_s(s):
    s = max(0.0, float(s))
    return f'{int(s // 60)}:{int(s % 60):02d}'


def _describe(task, res, secs):
    kind, arg = task
    if kind == 'A':
        cam = np.median(res.camera_errors) if res.camera_errors else math.nan
        by = {}
        for c in res.combinations:
            by.setdefault((c.variant, c.n_positions), []).append(c.error_3d)
        parts = [f'{v[0]}{n}={np.median(e):.3f}' for (v, n), e in sorted(by.items())]
        return (f'A trial seed {arg}: {len(res.recorded_positions)}/{res.n_positions} positions '
                f'recorded, {len(res.combinations)} grids, camera mic error median {cam * 1000:.1f} mm, '
                f'median 3D error ' + ' '.join(parts) + f' m ({secs:.1f} s)')
    if kind == 'B':
        e = ' '.join(f'{k}={v[0]:.3f}' for k, v in res.errors.items())
        d = res.discovery
        return (f'B trial seed {arg}: discovery found {d.get("found")} after '
                f'{d.get("turned_rad", 0):.2f} rad ({d.get("reason")}), in view {res.in_view}, '
                f'3D error {e} m ({secs:.1f} s)')
    return (f'Figure 3 point {arg[0]:g} deg, d = {arg[1]:g} m: simulated '
            f'{res["simulated_max_error_m"] * 1000:.2f} mm vs closed form '
            f'{res["closed_form_m"] * 1000:.2f} mm ({secs:.1f} s)')


def run_tasks(tasks, array_file, workers, log=print, source_reference='microphones', floor_reflection=None,
              stop_turns=None):
    """Run ``tasks`` on ``workers`` processes; log one line per finished task with elapsed time and ETA."""
    total_cost = sum(COST[k] for k, _ in tasks)
    done_cost, results = 0.0, []
    start = time.monotonic()
    if workers <= 1:
        _init_worker(array_file, source_reference, floor_reflection, stop_turns)
        iterator = (_run_task(t) for t in tasks)
        pool = None
    else:
        methods = multiprocessing.get_all_start_methods()
        ctx = multiprocessing.get_context('fork' if 'fork' in methods else None)
        pool = ctx.Pool(workers, initializer=_init_worker,
                        initargs=(array_file, source_reference, floor_reflection, stop_turns))
        iterator = pool.imap_unordered(_run_task, tasks)
    try:
        for i, (task, res, secs) in enumerate(iterator, 1):
            results.append((task, res, secs))
            done_cost += COST[task[0]]
            elapsed = time.monotonic() - start
            eta = elapsed / done_cost * (total_cost - done_cost) if done_cost else math.nan
            log(f'[{i}/{len(tasks)}] {_describe(task, res, secs)} | elapsed {_fmt_s(elapsed)}, '
                f'ETA {_fmt_s(eta)}')
    finally:
        if pool is not None:
            pool.close()
            pool.join()
    return results


def _write_csv(path, rows):
    if not rows:
        return
    with open(path, 'w', newline='') as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        for r in rows:
            w.writerow({k: (f'{v:.6g}' if isinstance(v, float) else v) for k, v in r.items()})


def figure5(results, path):
    """Classification rate, mean error vs threshold and ROC (paper's Figure 5), both variants."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    combos = [c for r in results for c in r.combinations]
    fig, axes = plt.subplots(3, 1, figsize=(6.4, 10))
    colors = {3: 'tab:blue', 4: 'tab:orange', 5: 'tab:green'}
    Lmax = max([c.log_likelihood for c in combos if math.isfinite(c.log_likelihood)] + [1.0])
    thr = np.linspace(0.0, Lmax, 300)
    for variant, ls in (('camera', '-'), ('known', '--')):
        for n in COMBINATION_SIZES:
            cs = [c for c in combos if c.variant == variant and c.n_positions == n]
            if not cs:
                continue
            cur = threshold_curves([c.log_likelihood for c in cs], [c.error_3d for c in cs], thr)
            lab = f'{n} positions ({variant})'
            axes[0].plot(thr, cur['accepted'] * 100, ls, color=colors[n], label=lab)
            axes[1].plot(thr, cur['mean_error'], ls, color=colors[n], label=lab)
            axes[2].plot(cur['negative'] * 100, cur['positive'] * 100, ls, color=colors[n], label=lab)
    axes[0].set_ylabel('classification rate (% accepted)')
    axes[0].set_xlabel('log-likelihood threshold L_c')
    axes[1].set_ylabel('mean 3D error of accepted (m)')
    axes[1].set_xlabel('log-likelihood threshold L_c')
    axes[2].set_xlabel('% of all estimates accepted and > 0.2 m off')
    axes[2].set_ylabel('% of all estimates accepted and within 0.2 m')
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=7)
    axes[0].set_title('Experiment A (solid: camera-located microphones, dashed: known positions)', fontsize=9)
    fig.tight_layout()
    fig.savefig(str(path), dpi=100)
    plt.close(fig)


def figure_b(results, path):
    """Per-trial 3D errors of experiment B, per configuration."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    results = sorted(results, key=lambda r: r.seed)
    fig, ax = plt.subplots(figsize=(7, 3.6))
    x = np.arange(len(results))
    for j, (v, col) in enumerate((('known', 'tab:green'), ('camera', 'tab:blue'), ('robot_only', 'tab:red'))):
        e = [r.errors.get(v, (math.nan,))[0] for r in results]
        ax.bar(x + (j - 1) * 0.27, e, 0.27, color=col, label=v.replace('_', '-'))
    ax.axhline(TARGET_B, color='k', ls=':', lw=0.8, label=f'target {TARGET_B} m')
    ax.set_xticks(x)
    ax.set_xticklabels([str(r.seed) for r in results])
    ax.set_xlabel('trial (seed)')
    ax.set_ylabel('3D error (m)')
    ax.set_yscale('log')
    ax.legend(fontsize=8)
    ax.grid(True, axis='y', alpha=0.3)
    fig.tight_layout()
    fig.savefig(str(path), dpi=100)
    plt.close(fig)


def _cell(row, key):
    """Format a Table 1 cell: ``row[key]`` in m to the millimetre, '-' without a row."""
    return f'{row[key]:.3f}' if row else '-'


def _table1_lines(rows):
    """Table 1 beside the paper's numbers and the targets (markdown lines)."""
    lines = ['Mean error (m) at the log-likelihood threshold accepting 80 % of the estimates. '
             '"2D grid": the combination localized on a one-layer grid at the source height (the '
             'paper\'s 2D localization); "2D of 3D": horizontal error of the 3D estimate.', '',
             '| positions | grids | 2D grid camera | 2D grid known | 2D of 3D camera | 2D of 3D known | '
             '2D paper | 2D target | 3D camera | 3D known | 3D paper | 3D target |',
             '|---|---|---|---|---|---|---|---|---|---|---|---|']
    by = {(r['variant'], r['positions']): r for r in rows}
    for n in COMBINATION_SIZES:
        c, k = by.get(('camera', n)), by.get(('known', n))
        if c is None and k is None:
            continue
        ref = c or k
        lines.append(f'| {n} | {ref["grids"]} | {_cell(c, "mean_plane")} | {_cell(k, "mean_plane")} | '
                     f'{_cell(c, "mean_2d")} | {_cell(k, "mean_2d")} | {PAPER_TABLE1[n][0]:.2f} | '
                     f'<= {TARGET_TABLE1[n][0]:.2f} | {_cell(c, "mean_3d")} | {_cell(k, "mean_3d")} | '
                     f'{PAPER_TABLE1[n][1]:.2f} | <= {TARGET_TABLE1[n][1]:.2f} |')
    return lines


def _other_readings_lines(rows):
    """Tabulate the estimates by margin, the paper's centroid estimates and every estimate (markdown)."""
    lines = ['', 'Other readings at 80 % acceptance (m): the estimate accepted by its ambiguity margin '
             '(score minus the best distinct competitor\'s, a log-likelihood ratio) instead of L_c, and '
             'the paper\'s estimate (weighted centroid of the cluster of largest L_c, no sub-cell '
             'refinement) at the L_c threshold:', '',
             '| variant | positions | 3D by margin | 2D of 3D by margin | 3D centroid (paper\'s) | '
             '2D of 3D centroid |', '|---|---|---|---|---|---|']
    for r in rows:
        lines.append(f'| {r["variant"]} | {r["positions"]} | {r["mean_3d_margin"]:.3f} | '
                     f'{r["mean_2d_margin"]:.3f} | {r["mean_3d_centroid"]:.3f} | '
                     f'{r["mean_2d_centroid"]:.3f} |')
    lines += ['', 'Every estimate (no threshold), m:', '',
              '| variant | positions | L_c threshold (80 %) | mean 3D all | median 3D all | '
              'mean 2D of 3D all | mean 2D grid all | 3D within 0.2 m |',
              '|---|---|---|---|---|---|---|---|']
    for r in rows:
        lines.append(f'| {r["variant"]} | {r["positions"]} | {r["threshold"]:.0f} | '
                     f'{r["mean_3d_all"]:.3f} | {r["median_3d_all"]:.3f} | {r["mean_2d_all"]:.3f} | '
                     f'{r["mean_plane_all"]:.3f} | {r["within_0.2"] * 100:.0f} % |')
    return lines + ['']


def _experiment_a_outputs(a, out, summary):
    """Experiment A: table1.csv, figure5.png, ``summary['table1']``; returns its results.md lines."""
    rows = summarize_hand(a)
    _write_csv(out / 'table1.csv', rows)
    figure5(a, out / 'figure5.png')
    summary['table1'] = rows
    n_pos = [r.n_positions for r in a]
    rec = sum(len(r.recorded_positions) for r in a)
    cam = np.array([e for r in a for e in r.camera_errors])
    lines = ['## Experiment A: two wireless microphones moved by hand (Table 1)', '',
             f'{len(a)} trials, {sum(n_pos)} pair positions ({min(n_pos)}-{max(n_pos)} per trial), '
             f'{rec} recorded (both microphones located by the camera).', '']
    if cam.size:
        lines += ['Camera-located microphone error per image: median '
                  f'{np.median(cam) * 1000:.1f} mm, 95th percentile '
                  f'{np.percentile(cam, 95) * 1000:.1f} mm, max {cam.max() * 1000:.1f} mm.', '']
    combos = [c for r in a for c in r.combinations]
    further = [c.further_sources for c in combos]
    lines += [f'Further sources listed by explaining away (each a false source: one source per trial): '
              f'{sum(further)} in {sum(f > 0 for f in further)} of {len(combos)} combinations.', '']
    return lines + _table1_lines(rows) + _other_readings_lines(rows)


def _experiment_b_trial_rows(b):
    """One experiment_b_trials.csv row per trial, by seed."""
    trial_rows = []
    for r in sorted(b, key=lambda r: r.seed):
        row = {'seed': r.seed}
        for v, e in r.errors.items():
            row[f'{v}_3d'] = e[0]
            row[f'{v}_2d'] = e[1]
        row['found'] = ' '.join(r.discovery.get('found', []))
        row['turned_rad'] = r.discovery.get('turned_rad', math.nan)
        row['in_view'] = '|'.join(','.join(v) or '-' for v in r.in_view)
        row['camera_mic_error_max'] = max(r.camera_errors.values()) if r.camera_errors else math.nan
        trial_rows.append(row)
    return trial_rows


def _experiment_b_outputs(b, out, summary):
    """Experiment B: its CSVs, experiment_b.png, ``summary['experiment_b']``; returns its lines."""
    rows = summarize_discovery(b)
    _write_csv(out / 'experiment_b.csv', rows)
    _write_csv(out / 'experiment_b_trials.csv', _experiment_b_trial_rows(b))
    figure_b(b, out / 'experiment_b.png')
    summary['experiment_b'] = rows
    found = sum(len(r.discovery.get('found', [])) for r in b)
    expected = sum(len(r.discovery.get('found', [])) + len(r.discovery.get('missing', [])) for r in b)
    turns = [r.discovery.get('turned_rad', math.nan) for r in b]
    lines = ['## Experiment B: 2 robot + 2 discovered wireless microphones', '',
             f'{len(b)} trials; discovery found {found}/{expected} wireless microphones, turning '
             f'{np.nanmean(turns):.2f} rad on average (max {np.nanmax(turns):.2f}).', '',
             '| configuration | trials | mean 3D | median 3D | max 3D | mean 2D | paper | target |',
             '|---|---|---|---|---|---|---|---|']
    for r in rows:
        paper = PAPER_B['robot_only'] if r['configuration'] == 'robot_only' else PAPER_B['wireless']
        target = '-' if r['configuration'] == 'robot_only' else f'<= {TARGET_B:.2f}'
        lines.append(f'| {r["configuration"]} | {r["trials"]} | {r["mean_3d"]:.3f} | '
                     f'{r["median_3d"]:.3f} | {r["max_3d"]:.3f} | {r["mean_2d"]:.3f} | {paper:.2f} | '
                     f'{target} |')
    further = {}
    for r in b:
        for v, n in r.further_sources.items():
            further[v] = further.get(v, 0) + n
    lines += ['', 'Further sources listed by explaining away (one source per trial: each a false one): '
              + ', '.join(f'{v} {n}' for v, n in sorted(further.items())) + '.']
    return lines + ['']


def _figure3_outputs(f3, out, summary):
    """Figure 3: figure3.csv, figure3.png, ``summary['figure3']``; returns its results.md lines."""
    from dynarray_ros.evaluation import error_analysis
    _write_csv(out / 'figure3.csv', f3)
    error_analysis.figure3(out / 'figure3.png', simulated=f3)
    summary['figure3'] = f3
    rel = [abs(r['simulated_max_error_m'] / r['closed_form_m'] - 1) for r in f3
           if math.isfinite(r['simulated_max_error_m'])]
    lines = ['## Figure 3: acceptable inter-microphone error for 5 deg', '',
             '| angle (deg) | baseline (m) | closed form (mm) | simulated (mm) |', '|---|---|---|---|']
    for r in f3:
        lines.append(f'| {r["theta_deg"]:g} | {r["baseline_m"]:g} | {r["closed_form_m"] * 1000:.2f} | '
                     f'{r["simulated_max_error_m"] * 1000:.2f} |')
    if rel:
        lines += ['', 'Simulated vs closed form: median relative difference '
                      f'{np.median(rel) * 100:.1f} %, max {np.max(rel) * 100:.1f} %.']
    return lines + ['']


def write_outputs(results, out, mode, seconds, workers, source_reference='microphones',
                  floor_reflection=None, stop_turns=None):
    """Tables (markdown + CSV), figures and summary.json from the task results."""
    out.mkdir(parents=True, exist_ok=True)
    a = [r for (k, _), r, _ in results if k == 'A']
    b = [r for (k, _), r, _ in results if k == 'B']
    f3 = sorted([r for (k, _), r, _ in results if k == 'F3'],
                key=lambda r: (r['baseline_m'], r['theta_deg']))
    summary = {'mode': mode, 'seconds': seconds, 'workers': workers, 'source_reference': source_reference,
               'floor_reflection': floor_reflection,
               'stop_headings': 1 if stop_turns is None else stop_turns.headings,
               'stop_turn_rad': None if stop_turns is None else stop_turns.turn}
    where = 'at the microphones' if source_reference == 'microphones' else '1 m from the source'
    floor = ('the floor reflects like the walls' if floor_reflection is None else
             f'floor pressure reflection coefficient {floor_reflection:g} (the walls\' from RT60)')
    lines = [f'# Evaluation results ({mode} run, {seconds:.0f} s wall on {workers} worker(s))', '',
             f'Source 65 dBA {where}, ambient 49 dBA, robot ego-noise 51 dBA (A-weighted); {floor}.', '']
    if stop_turns is not None:
        lines += [f'Experiment B: the robot records each stop at {stop_turns.headings} headings '
                  f'{stop_turns.turn:.3f} rad apart.', '']
    if a:
        lines += _experiment_a_outputs(a, out, summary)
    if b:
        lines += _experiment_b_outputs(b, out, summary)
    if f3:
        lines += _figure3_outputs(f3, out, summary)
    (out / 'results.md').write_text('\n'.join(lines) + '\n')
    with open(out / 'summary.json', 'w') as f:
        json.dump(summary, f, indent=1, default=float)
    return summary


def build_tasks(args):
    """Return the task list of a run."""
    if args.quick:
        a_seeds, b_seeds = range(2), range(3)
        f3 = [(30.0, 0.3), (80.0, 0.3), (60.0, 1.0), (90.0, 2.0)]
    else:
        a_seeds, b_seeds = range(8), range(10)
        f3 = [(a, d) for d in (0.3, 1.0, 2.0) for a in (15.0, 30.0, 45.0, 60.0, 75.0, 80.0, 90.0)]
    if args.trials_a is not None:
        a_seeds = range(args.trials_a)
    if args.trials_b is not None:
        b_seeds = range(args.trials_b)
    exps = set(args.experiments.split(','))
    tasks = []
    # the long trials first so the two workers finish together
    if 'A' in exps:
        tasks += [('A', args.seed_offset + s) for s in a_seeds]
    if 'B' in exps:
        tasks += [('B', args.seed_offset + s) for s in b_seeds]
    if 'fig3' in exps:
        tasks += [('F3', p) for p in f3]
    return tasks


def main(argv=None):
    """Entry point of ``evaluate`` (see the module docstring); returns the exit code."""
    parser = argparse.ArgumentParser(prog='evaluate', description=__doc__.split('\n\n')[0].strip('`\n '))
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument('--full', action='store_true', help='regenerate everything (default)')
    mode.add_argument('--quick', action='store_true', help='a small run for CI')
    parser.add_argument('--output', default='evaluation_output', help='folder for tables and figures')
    parser.add_argument('--workers', type=int, default=min(2, os.cpu_count() or 1), help='processes')
    parser.add_argument('--experiments', default='A,B,fig3', help='comma list of A, B, fig3')
    parser.add_argument('--trials-a', type=int, default=None, help='override the number of A trials')
    parser.add_argument('--trials-b', type=int, default=None, help='override the number of B trials')
    parser.add_argument('--seed-offset', type=int, default=0, help='first trial seed')
    parser.add_argument('--array-file', default='', help='array description (default: the installed one)')
    parser.add_argument('--source-reference', choices=('microphones', '1m'), default='microphones',
                        help='where the source is 65 dBA: at the microphones (default) or 1 m away')
    parser.add_argument('--floor-reflection', type=float, default=None,
                        help='pressure reflection coefficient of the floor in [0, 1] (e.g. 0.5 for a '
                             'carpet); default: the same as the walls')
    parser.add_argument('--stop-headings', type=int, default=1,
                        help='experiment B: headings the robot records at at each stop, turning in place '
                             '(default 1: the paper\'s protocol)')
    parser.add_argument('--stop-turn', type=float, default=math.pi / 2,
                        help='experiment B: turn between those headings, rad (default pi/2)')
    args = parser.parse_args(argv)
    from dynarray_ros.acoustics.stop_turns import StopTurnSettings
    from dynarray_ros.core.array_config import default_array_file
    array_file = args.array_file or str(default_array_file())
    bad = set(args.experiments.split(',')) - {'A', 'B', 'fig3'}
    if bad:
        parser.error(f'unknown experiments {sorted(bad)}; choose from A, B, fig3')
    if args.workers < 1:
        parser.error('--workers must be >= 1')
    if args.floor_reflection is not None and not 0.0 <= args.floor_reflection <= 1.0:
        parser.error(f'--floor-reflection must be in [0, 1], got {args.floor_reflection}')
    try:
        stop_turns = (None if args.stop_headings == 1 else
                      StopTurnSettings(headings=args.stop_headings, turn=args.stop_turn))
    except ValueError as e:
        parser.error(f'--stop-headings / --stop-turn: {e}')
    tasks = build_tasks(args)
    mode_name = 'quick' if args.quick else 'full'
    print(f'evaluate ({mode_name}): {len(tasks)} tasks on {args.workers} worker(s), array {array_file}, '
          f'output {args.output}', flush=True)
    t0 = time.monotonic()
    results = run_tasks(tasks, array_file, args.workers, log=lambda s: print(s, flush=True),
                        source_reference=args.source_reference, floor_reflection=args.floor_reflection,
                        stop_turns=stop_turns)
    seconds = time.monotonic() - t0
    out = Path(args.output)
    write_outputs(results, out, mode_name, seconds, args.workers, args.source_reference,
                  args.floor_reflection, stop_turns)
    print((out / 'results.md').read_text())
    print(f'evaluate: done in {_fmt_s(seconds)} ({seconds:.0f} s); wrote {out.resolve()}', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
