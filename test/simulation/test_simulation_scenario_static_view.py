# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
An unchanged camera view re-uses its noise-free render: the frames keep the full render's statistics.

Tolerances (grey levels, 0..255): with the same noise draws, frames differ by at most 1 level in under 5 %
of the pixels (the rounding of the noise-free value, at most 0.5 level in a pixel's mean, 0.1 on average
over the image); the noise standard deviation agrees within 5 %.
"""

import numpy as np
import pytest

from dynarray_ros.core.array_config import default_array_file, load_array_config
from dynarray_ros.simulation.simulation_scenario import default_scenario_file, load_scenario, SimulatedWorld

N_FRAMES = 24


@pytest.fixture(scope='module')
def worlds():
    cfg = load_array_config(str(default_array_file()))
    sc = load_scenario(default_scenario_file(), cfg)
    out = []
    for reuse in (True, False):
        w = SimulatedWorld(sc, cfg, run_tour=False)
        stop = sc.tour[0]
        w.robot.x, w.robot.y, w.robot.yaw = float(stop.position[0]), float(stop.position[1]), float(stop.yaw)
        w.reuse_static_render = reuse
        out.append(w)
    return out


def _frames(world, n):
    return [world.render_image() for _ in range(n)]


def test_static_view_frames_have_the_full_renders_statistics(worlds):
    fast, full = worlds
    a, b = _frames(fast, N_FRAMES), _frames(full, N_FRAMES)
    assert fast._clean_render is not None and full._clean_render is None  # the cache was used
    sa = np.stack([r.gray for r in a]).astype(float)
    sb = np.stack([r.gray for r in b]).astype(float)
    sigma = 0.5 * (sa.std(axis=0).mean() + sb.std(axis=0).mean())
    assert sigma > 0.5  # there is noise at all (scenario pixel_noise, grey levels)
    assert sa.std(axis=0).mean() == pytest.approx(sb.std(axis=0).mean(), rel=0.05)
    # the frames are independent draws, not one frozen frame
    assert np.mean(sa[1] != sa[2]) > 0.3
    # both worlds draw the same noise (same seed, the same draws per frame), so frame by frame they
    # differ only where rounding the noise-free value moves a pixel across a rounding boundary
    diff = sa - sb
    assert np.max(np.abs(diff)) <= 1.0
    assert np.mean(diff != 0) < 0.05
    assert abs(diff.mean()) < 0.05 and np.abs(diff.mean(axis=0)).mean() < 0.1
    assert a[-1].visible_ids == b[-1].visible_ids and a[-1].visible_ids
    for k, corners in b[-1].true_corners.items():
        np.testing.assert_allclose(a[-1].true_corners[k], corners)


def test_a_new_view_is_rendered_in_full(worlds):
    fast, _ = worlds
    fast.render_image()
    fast.robot.yaw += 0.05
    res = fast.render_image()
    assert fast._clean_render is None  # the cache was dropped for the new pose
    fast.robot.yaw -= 0.05
    assert res.visible_ids
