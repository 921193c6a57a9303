# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Coarse-to-fine likelihood against the full-resolution one, side by side on the same evaluation scenes.

Each scene is ``bench/accuracy.py``'s (``scenes.random_scene(seed)``: reverberant room, 2 robot and 2
wireless microphones, 40 packets from 4 robot locations), rendered once; its packets are localized on the
same grid extent at each ``--resolution`` twice, with ``LikelihoodSettings(coarse_to_fine=False)`` (every
cell at full resolution) and with the coarse-to-fine path forced on (``coarse_min_cells=0``, so grids below
the default size threshold use it too), with the wireless microphones and with the robot microphones
alone.  Printed per scene: both 3D errors, the distance between the two estimates and ms per packet; then
means, medians, maxima and how many estimates moved by more than a cell.

Usage::

    python bench/coarse_to_fine_accuracy.py                       # 20 scenes at 0.1 and 0.05 m
    python bench/coarse_to_fine_accuracy.py --scenes 5 --resolution 0.05
"""

import argparse
from pathlib import Path
import sys

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine_line import machine_line  # noqa: E402

from dynarray_ros.acoustics.spatial_likelihood import LikelihoodSettings  # noqa: E402
from dynarray_ros.core.spatial_grid import GridSpec  # noqa: E402
from dynarray_ros.evaluation import scenes  # noqa: E402

PATHS = {'full': LikelihoodSettings(coarse_to_fine=False), 'coarse': LikelihoodSettings(coarse_min_cells=0)}


def compare_scene(seed, resolution, rec):
    """Errors, estimates and ms per packet of both paths on scene ``seed`` at ``resolution`` m cells."""
    base = scenes.DEFAULT_GRID
    scene = scenes.random_scene(seed, grid=GridSpec(base.min, base.max, resolution))
    out = {}
    for wireless in (True, False):
        for name, settings in PATHS.items():
            r = scenes.localize_scene(scene, rec, use_wireless=wireless, likelihood=settings)
            out[wireless, name] = (r.error, r.estimate, 1e3 * r.seconds / max(r.packets_used, 1))
    return out


def summary(rows, resolution):
    """Print the means, medians and maxima of both paths and how many estimates moved."""
    for wireless in (True, False):
        label = 'wireless' if wireless else 'robot only'
        err = {n: np.array([r[wireless, n][0] for r in rows]) for n in PATHS}
        moved = np.array([np.linalg.norm(r[wireless, 'full'][1] - r[wireless, 'coarse'][1])
                          if r[wireless, 'full'][1] is not None and r[wireless, 'coarse'][1] is not None
                          else np.inf for r in rows])
        ms = {n: np.median([r[wireless, n][2] for r in rows]) for n in PATHS}
        print(f'{resolution:g} m, {label:10s}: full mean {err["full"].mean():.3f} median '
              f'{np.median(err["full"]):.3f} max {err["full"].max():.3f} m | coarse to fine mean '
              f'{err["coarse"].mean():.3f} median {np.median(err["coarse"]):.3f} max '
              f'{err["coarse"].max():.3f} m'
              f' | estimates moved > {resolution:g} m: {int(np.sum(moved > resolution))} of {len(rows)} '
              f'| ms per packet {ms["full"]:.1f} vs {ms["coarse"]:.1f}')


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    ap.add_argument('--scenes', type=int, default=20, help='number of scenes (default 20)')
    ap.add_argument('--first', type=int, default=0, help='first seed (default 0)')
    ap.add_argument('--resolution', default='0.1,0.05', help='comma-separated cell sizes, m')
    args = ap.parse_args(argv)
    resolutions = [float(r) for r in args.resolution.split(',') if r]
    print(machine_line())
    rows = {r: [] for r in resolutions}
    print('seed  cells m | wireless: full  coarse  moved | robot only: full  coarse  moved | ms/packet full '
          'coarse')
    for seed in range(args.first, args.first + args.scenes):
        scene = scenes.random_scene(seed)
        rec = scenes.record_scene(scene, scenes.build_acoustic_scene(scene, room=scenes.scene_room(scene)))
        for res in resolutions:
            row = compare_scene(seed, res, rec)
            rows[res].append(row)
            cells = []
            for wireless in (True, False):
                (ef, pf, _), (ec, pc, _) = row[wireless, 'full'], row[wireless, 'coarse']
                moved = np.linalg.norm(pf - pc) if pf is not None and pc is not None else np.inf
                cells.append(f'{ef:6.3f} {ec:6.3f} {moved:6.3f}')
            print(f'{seed:4d}  {res:5.2f}   | {cells[0]}      | {cells[1]}        | '
                  f'{row[True, "full"][2]:6.1f} {row[True, "coarse"][2]:6.1f}', flush=True)
    print()
    for res in resolutions:
        summary(rows[res], res)
    return 0


if __name__ == '__main__':
    sys.exit(main())
