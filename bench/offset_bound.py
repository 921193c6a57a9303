# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
How much microphones 1 cm off must cost: a linear-Gaussian bound over the robustness bench's geometries.

For each base scene of ``bench/accuracy.py`` (``scenes.random_scene(seed)``) the measurements are every
microphone's arrival times of the direct sound and of its floor image at every stop, each with Gaussian
noise of ``sigma_t`` s, and one unknown emission time per stop (the source signal is unknown).  The
unknowns are the source (3), the emission times, and, in the offset rows, a 3D offset of every
microphone (the robot's fixed in its base frame, the same at every stop) with the bench's ``mic1cm``
covariance ((1 cm)^2 / 3 per axis: 1 cm in a random direction) as its prior.  Linearized at the truth:

- ``nominal``: the source's error covariance with the positions exact, ``[(H^T H)^-1]_ss sigma_t^2``;
- ``efficient``: with the offsets as nuisance parameters under their prior (the hybrid bound: no
  estimator that knows only the prior does better on average);
- ``least squares, offsets as zero``: the estimator that takes the told positions as exact.

Each row gives the mean over the scenes of ``E|e|`` (Monte Carlo over the error's Gaussian) and the ratio
to nominal, for a few ``sigma_t``; the docs quote the ``sigma_t`` whose nominal median is the localizer's
(0.0135 m over seeds 0-59: 27 us).

Usage::

    python bench/offset_bound.py                 # seeds 0-59
    python bench/offset_bound.py --scenes 10 --sigma-us 27
"""

import argparse
from pathlib import Path
import sys

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine_line import machine_line  # noqa: E402

from dynarray_ros.evaluation import scenes  # noqa: E402

#: the bench's offset: 1 cm in a random direction, i.e. (1 cm)^2 / 3 per axis
OFFSET_M = 0.01
#: Monte Carlo draws per scene for E|e| and for the least-squares estimator's error
DRAWS = 4000


def design(scene):
    """
    Return the arrival times' Jacobian at the truth and the numbers of microphones and stops.

    Rows: stop x microphone x path (direct, floor image); columns: the source (3), 3 offsets per
    microphone, an emission time per stop; s per m (s per s for the emission times).
    """
    s = scene.source_position
    image = np.array([s[0], s[1], 2.0 * scene.origin[2] - s[2]])
    flip = np.diag([1.0, 1.0, -1.0])
    n_mic, n_robot, n_loc = len(scene.channel_names), len(scene.robot_microphones), scene.n_locations
    rows = []
    for k in range(n_loc):
        mics = scene.mic_positions(k)
        rot = np.asarray(scene.robot_pose(k).rotation, float)
        for i in range(n_mic):
            for src, jac in ((s, np.eye(3)), (image, flip)):
                u = (src - mics[i]) / np.linalg.norm(src - mics[i])
                row = np.zeros(3 + 3 * n_mic + n_loc)
                row[:3] = u @ jac / scene.speed_of_sound
                row[3 + 3 * i:6 + 3 * i] = -(u @ (rot if i < n_robot else np.eye(3))) / scene.speed_of_sound
                row[3 + 3 * n_mic + k] = 1.0
                rows.append(row)
    return np.array(rows), n_mic, n_loc


def _columns(n_mic, n_loc):
    source_and_times = np.r_[0:3, 3 + 3 * n_mic:3 + 3 * n_mic + n_loc]
    return source_and_times, np.arange(3, 3 + 3 * n_mic)


def mean_norm(cov, rng, draws=DRAWS):
    """E|e| (m) of e ~ N(0, ``cov`` (3, 3) m^2), by Monte Carlo."""
    return float(np.linalg.norm(rng.multivariate_normal(np.zeros(3), cov, draws), axis=1).mean())


def bounds(H, n_mic, n_loc, sigma_t, rng):
    """(nominal, efficient, least squares with the offsets as zero) mean errors, m, of one scene."""
    keep, offsets = _columns(n_mic, n_loc)
    A, B = H[:, keep], H[:, offsets]
    nominal = np.linalg.inv(A.T @ A)[:3, :3] * sigma_t ** 2
    info = H.T @ H / sigma_t ** 2
    info[3:3 + 3 * n_mic, 3:3 + 3 * n_mic] += np.eye(3 * n_mic) * 3.0 / OFFSET_M ** 2
    efficient = np.linalg.inv(info)[:3, :3]
    proj = np.linalg.pinv(A)[:3]
    d = rng.standard_normal((DRAWS, n_mic, 3))
    d = OFFSET_M * d / np.linalg.norm(d, axis=2, keepdims=True)
    noise = sigma_t * rng.standard_normal((DRAWS, H.shape[0]))
    ls = np.linalg.norm((d.reshape(DRAWS, -1) @ B.T + noise) @ proj.T, axis=1).mean()
    return mean_norm(nominal, rng), mean_norm(efficient, rng), float(ls)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    ap.add_argument('--scenes', type=int, default=60, help='number of scenes (default 60)')
    ap.add_argument('--first', type=int, default=0, help='first seed (default 0)')
    ap.add_argument('--sigma-us', default='10,20,27,40', help='arrival-time noise, us, comma-separated')
    args = ap.parse_args(argv)
    print(machine_line())
    rng = np.random.default_rng(0)
    designs = [design(scenes.random_scene(seed)) for seed in range(args.first, args.first + args.scenes)]
    print(f'{args.scenes} scenes (seeds {args.first}..{args.first + args.scenes - 1}); mean (median) over '
          'the scenes of E|e|, m; ratio of the means to nominal')
    for us in (float(x) for x in args.sigma_us.split(',')):
        rows = np.array([bounds(H, n, k, us * 1e-6, rng) for H, n, k in designs])
        mean, med = rows.mean(axis=0), np.median(rows, axis=0)
        print(f'sigma_t {us:5.1f} us: nominal {mean[0]:.4f} ({med[0]:.4f}) | efficient, offsets as nuisance '
              f'{mean[1]:.4f} ({med[1]:.4f}) x{mean[1] / mean[0]:.2f} | least squares, offsets as zero '
              f'{mean[2]:.4f} ({med[2]:.4f}) x{mean[2] / mean[0]:.2f}')


if __name__ == '__main__':
    main()
