# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Scenario files, robot kinematics and the scripted tour of the simulator (ROS-free)."""

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import yaml

from dynarray_ros.simulation.simulation_scenario import (default_scenario_file, load_scenario,
                                                         marker_rotation_facing, parse_scenario,
                                                         RobotKinematics, ScenarioError, TourController,
                                                         TourStop, wrap_angle)

ROOT = Path(__file__).resolve().parents[2]


def _array():
    """A minimal array description (duck-typed like array_config.ArrayConfig)."""
    mics = [SimpleNamespace(name='robot_left', channel=0, mount='robot', fiducial_id=None, offset=None,
                            size=None),
            SimpleNamespace(name='wireless_a', channel=2, mount='fiducial', fiducial_id=7,
                            offset=np.array([0.0, -0.1, 0.0]), size=None)]
    return SimpleNamespace(microphones=mics, fiducials=SimpleNamespace(size=0.12, dictionary='DICT_4X4_50'))


def _scenario_dict():
    return {
        'room': {'dimensions': [6.0, 5.0, 3.0], 'origin': [-3.0, -2.5, 0.0], 'rt60': 0.2},
        'source': {'position': [1.0, 0.5, 1.0]},
        'wireless_microphones': [{'name': 'wireless_a', 'marker_position': [2.0, 0.0, 1.0],
                                  'face_towards': [0.0, 0.0, 1.0]}],
        'tour': [{'position': [0.0, 0.0], 'yaw': 0.0, 'dwell': 1.0},
                 {'position': [-1.0, 1.0], 'yaw': 1.0, 'dwell': 0.5}],
    }


def test_wireless_microphone_hangs_below_an_upright_marker_facing_the_target():
    sc = parse_scenario(_scenario_dict(), _array())
    w = sc.wireless[0]
    assert (w.channel, w.fiducial_id, w.marker_size) == (2, 7, 0.12)
    R = w.marker_rotation
    assert np.allclose(R.T @ R, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)
    # printed face (marker +z) looks back along -x towards the target; marker +y is world up
    assert np.allclose(R[:, 2], [-1.0, 0.0, 0.0]) and np.allclose(R[:, 1], [0.0, 0.0, 1.0])
    # offset (0, -0.1, 0) in the marker frame: 10 cm straight below the square's centre
    assert np.allclose(w.position, [2.0, 0.0, 0.9])


def test_marker_rotation_facing_is_a_proper_rotation_for_any_direction():
    rng = np.random.default_rng(3)
    for _ in range(20):
        m, t = rng.uniform(-2, 2, 3), rng.uniform(-2, 2, 3)
        R = marker_rotation_facing(m, t)
        d = (t - m)[:2] / np.linalg.norm((t - m)[:2])
        assert np.allclose(R[:2, 2], d) and np.isclose(np.linalg.det(R), 1.0)
    with pytest.raises(ScenarioError, match='face_towards'):
        marker_rotation_facing([0, 0, 1], [0, 0, 2])


@pytest.mark.parametrize('mutate, key', [
    (lambda d: d['source'].pop('position'), 'source.position'),
    (lambda d: d['source'].update(position=[9.0, 0.0, 1.0]), 'source.position'),
    (lambda d: d['room'].update(dimensions=[6.0, -1.0, 3.0]), 'room.dimensions'),
    (lambda d: d['room'].update(dimensions=[6.0, 3.0]), 'room.dimensions'),
    (lambda d: d['room'].update(floor_reflection=1.5), 'room.floor_reflection'),
    (lambda d: d['room'].update(floor_reflection=-0.1), 'room.floor_reflection'),
    (lambda d: d['room'].update(floor_reflection='carpet'), 'room.floor_reflection'),
    (lambda d: d['wireless_microphones'][0].update(name='robot_left'), 'wireless_microphones[0].name'),
    (lambda d: d['wireless_microphones'][0].pop('face_towards'), 'wireless_microphones[0]'),
    (lambda d: d['tour'][1].update(dwell=-1.0), 'tour[1].dwell'),
    (lambda d: d['tour'][0].update(position=[0.0, float('nan')]), 'tour[0].position'),
    (lambda d: d.pop('room'), 'room'),
    (lambda d: d.update(camera={'encoding': 'bayer_xyzw8'}), 'camera.encoding'),
    (lambda d: d.update(camera={'encoding': 'mono16'}), 'camera.encoding'),
])
def test_malformed_scenario_is_refused_naming_the_key(mutate, key):
    d = _scenario_dict()
    mutate(d)
    with pytest.raises(ScenarioError) as info:
        parse_scenario(d, _array())
    assert str(info.value).startswith(key)


def test_floor_reflection_reaches_the_simulated_room():
    d = _scenario_dict()
    assert parse_scenario(d, _array()).room.floor_reflection is None
    d['room']['floor_reflection'] = 0.4
    sc = parse_scenario(d, _array())
    assert sc.room.floor_reflection == 0.4
    import dataclasses
    from dynarray_ros.core.array_config import load_array_config
    from dynarray_ros.simulation.simulation_scenario import SimulatedWorld
    cfg = load_array_config(ROOT / 'config' / 'array.yaml')
    sc = load_scenario(default_scenario_file(), cfg)
    sc = dataclasses.replace(sc, room=dataclasses.replace(sc.room, floor_reflection=0.4))
    assert SimulatedWorld(sc, cfg, run_tour=False).scene.room.floor_reflection == 0.4


def test_load_scenario_names_the_file(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('room: [1, 2\n')
    with pytest.raises(ScenarioError, match='bad.yaml'):
        load_scenario(bad, _array())
    good = tmp_path / 'good.yaml'
    good.write_text(yaml.safe_dump(_scenario_dict()))
    assert len(load_scenario(good, _array()).tour) == 2


def test_kinematics_follows_the_exact_arc_of_a_constant_command():
    v, w, T = 0.4, 0.5, 3.0
    robot = RobotKinematics(1.0, -1.0, 0.3, max_linear_speed=1.0, max_angular_speed=2.0)
    for _ in range(300):
        robot.step(T / 300, v, w)
    # circle of radius v / w around the centre left of the start heading
    r = v / w
    cx, cy = 1.0 - r * math.sin(0.3), -1.0 + r * math.cos(0.3)
    yaw = 0.3 + w * T
    assert math.isclose(robot.yaw, float(wrap_angle(yaw)), abs_tol=1e-9)
    assert np.allclose([robot.x, robot.y], [cx + r * math.sin(yaw), cy - r * math.cos(yaw)], atol=1e-9)
    # base-frame points follow the rigid motion
    p = robot.to_world(np.array([[1.0, 0.0, 1.2]]))[0]
    assert np.allclose(p, [robot.x + math.cos(robot.yaw), robot.y + math.sin(robot.yaw), 1.2])


def test_kinematics_clips_commands_to_the_speed_limits_and_ignores_nan():
    robot = RobotKinematics(max_linear_speed=0.5, max_angular_speed=1.0)
    robot.step(2.0, 3.0, 0.0)
    assert math.isclose(robot.x, 1.0)
    robot.step(1.0, 0.0, -5.0)
    assert math.isclose(robot.yaw, -1.0)
    robot.step(1.0, float('nan'), float('inf'))
    assert math.isclose(robot.x, 1.0) and math.isclose(robot.yaw, -1.0)


def _run_tour(stops, dt=0.02, t_max=120.0, start=(0.0, 0.0, 0.0)):
    robot = RobotKinematics(*start, max_linear_speed=0.5, max_angular_speed=1.2)
    tour = TourController(stops)
    t, log = 0.0, []
    while not tour.done and t < t_max:
        v, w = tour.command(t, robot)
        log.append((t, robot.x, robot.y, robot.yaw, tour.dwelling, tour.index))
        robot.step(dt, v, w)
        t += dt
    return tour, robot, np.array(log), t


def test_tour_visits_every_stop_at_its_yaw_and_dwells_still():
    stops = [TourStop(np.array([1.5, 0.0]), 1.0, 2.0), TourStop(np.array([0.0, 1.0]), -2.5, 1.0),
             TourStop(np.array([-1.0, -1.0]), 0.0, 1.5)]
    tour, robot, log, t = _run_tour(stops)
    assert tour.done and t < 60.0
    assert [i for i, _ in tour.arrivals] == [0, 1, 2]
    for i, stop in enumerate(stops):
        at = log[(log[:, 5] == i) & (log[:, 4] == 1)]
        # stands within tolerance of the stop, at its yaw, without moving, for the whole dwell time
        assert np.all(np.hypot(at[:, 1] - stop.position[0], at[:, 2] - stop.position[1]) < 0.05)
        assert np.all(np.abs(wrap_angle(at[:, 3] - stop.yaw)) < 0.03)
        assert np.ptp(at[:, 1]) < 1e-12 and np.ptp(at[:, 3]) < 1e-12
        assert at[-1, 0] - at[0, 0] >= stop.dwell_s - 0.03
    # between stops it never strays far from the straight line (turns on the spot first)
    a, b = np.array([0.0, 0.0]), stops[0].position
    leg = log[(log[:, 5] == 0) & (log[:, 4] == 0)]
    d = leg[:, 1:3] - a
    off = np.abs((b - a)[0] * d[:, 1] - (b - a)[1] * d[:, 0]) / np.linalg.norm(b - a)
    assert off.max() < 0.1
    assert tour.command(t, robot) == (0.0, 0.0)


def test_empty_tour_is_done_at_once():
    tour = TourController([])
    assert tour.done and tour.command(0.0, RobotKinematics()) == (0.0, 0.0)


def test_default_scenario_file_is_found_and_its_markers_face_the_camera_at_every_stop():
    path = default_scenario_file()
    assert Path(path).is_file()
    from dynarray_ros.core.array_config import load_array_config
    from dynarray_ros.core.geometry import quaternion_to_matrix
    cfg = load_array_config(ROOT / 'config' / 'array.yaml')
    sc = load_scenario(path, cfg)
    assert len(sc.tour) == 4 and len(sc.wireless) == 2
    assert np.all(sc.room.contains(np.array([w.position for w in sc.wireless])))
    R_bc = quaternion_to_matrix(cfg.camera.orientation)
    t_bc = np.asarray(cfg.camera.position, dtype=float)
    K = sc.camera.matrix()
    for stop in sc.tour:
        robot = RobotKinematics(stop.position[0], stop.position[1], stop.yaw)
        R_wc = robot.rotation() @ R_bc
        t_wc = robot.to_world(t_bc[None])[0]
        for w in sc.wireless:
            p_cam = R_wc.T @ (w.marker_position - t_wc)
            assert p_cam[2] > 0.5, f'{w.name} is behind the camera at stop {stop.position}'
            u = K @ (p_cam / p_cam[2])
            assert 40 < u[0] < sc.camera.width - 40 and 40 < u[1] < sc.camera.height - 40
            # the printed face is turned at most 60 degrees away from the camera
            to_cam = (t_wc - w.marker_position) / np.linalg.norm(t_wc - w.marker_position)
            assert to_cam @ w.marker_rotation[:, 2] > 0.5


@pytest.fixture(scope='module')
def played():
    from dynarray_ros.core.array_config import load_array_config
    from dynarray_ros.simulation.simulation_scenario import SimulatedWorld
    cfg = load_array_config(ROOT / 'config' / 'array.yaml')
    sc = load_scenario(default_scenario_file(), cfg)
    return SimulatedWorld(sc, cfg)


def test_world_camera_sees_the_markers_where_the_frame_chain_puts_them(played):
    w = played
    stop = w.scenario.tour[0]
    w.robot.x, w.robot.y, w.robot.yaw = float(stop.position[0]), float(stop.position[1]), float(stop.yaw)
    res = w.render_image()
    assert sorted(res.visible_ids) == [7, 8]
    T_cw = w.camera_transform().inverse()
    for mic in w.scenario.wireless:
        # the marker's centre, through world -> base -> camera optical frame and the intrinsics
        centre = w.camera.project(T_cw.apply(mic.marker_position)[None])[0]
        assert np.allclose(res.true_corners[mic.fiducial_id].mean(axis=0), centre, atol=0.5)


def test_world_audio_delays_match_the_geometry_in_world_coordinates(played):
    from dynarray_ros.acoustics.gcc_phat import delay_table, gcc_phat
    w = played
    fs, c = w.config.sample_rate, w.config.speed_of_sound
    frames = w.render_audio(3.0, 4096)
    assert frames.dtype == np.float32 and frames.shape == (len(w.channel_names), 4096)
    assert 0.001 < float(np.abs(frames).max()) < 0.9  # well inside full scale
    pos = w.microphone_positions()
    dist = np.linalg.norm(pos - w.source_position(), axis=1)
    a, b = w.channel_names.index('robot_left'), w.channel_names.index('wireless_a')
    delays = delay_table(0.02, 4001)
    cc = gcc_phat(frames[a], frames[b], fs, delays)
    expected = (dist[b] - dist[a]) / c  # peak at the lag of b behind a
    assert abs(delays[np.argmax(cc)] - expected) < 1.5 / fs
    # consecutive packets continue each other (the scene is static while the robot stands still)
    whole = w.render_audio(3.0, 4096)
    halves = np.hstack([w.render_audio(3.0, 2048), w.render_audio(3.0 + 2048 / fs, 2048)])
    assert np.allclose(whole, halves, atol=1e-6)


def test_velocity_commands_override_the_tour_while_fresh(played):
    w = played
    w.tour = TourController([])  # no tour: the robot stands still without commands
    w.robot.x, w.robot.y, w.robot.yaw = 0.0, 0.0, 0.0
    w.command_velocity(0.2, 1.0, hold_s=0.5)
    assert w.under_command
    w.advance(1.0)
    # drove the 0.5 s arc the command held, then stopped
    assert w.n_commands == 1 and not w.under_command
    assert math.isclose(w.robot.yaw, 0.5, abs_tol=1e-9)
    assert math.isclose(w.robot.x, 0.2 * math.sin(0.5), abs_tol=1e-9)


@pytest.mark.slow
def test_core_only_demo_localizes_the_source_on_a_short_tour(tmp_path):
    from dynarray_ros.ros.demo import main
    doc = yaml.safe_load(Path(default_scenario_file()).read_text())
    doc['tour'] = [dict(s, dwell=1.5) for s in doc['tour'][:2]]
    scenario = tmp_path / 'short.yaml'
    scenario.write_text(yaml.safe_dump(doc))
    assert main(['--core-only', '--scenario', str(scenario), '--output', str(tmp_path / 'out')]) == 0
    assert (tmp_path / 'out' / 'evidence_grid.png').stat().st_size > 10000


@pytest.mark.parametrize('encoding', ['bayer_rggb8', 'bayer_grbg8'])
def test_bayer_camera_publishes_its_raw_mosaic_and_the_localizer_uses_it(encoding):
    """A ``bayer_*8`` scenario camera sends the raw mosaic, which mic_localizer refines corners on."""
    from dynarray_ros.core.array_config import load_array_config
    from dynarray_ros.ros.codecs.image import image_to_gray, pixels_to_image
    from dynarray_ros.simulation.simulation_scenario import SimulatedWorld
    from dynarray_ros.vision.mic_localization import MicLocalizer
    cfg = load_array_config(ROOT / 'config' / 'array.yaml')
    data = yaml.safe_load(Path(default_scenario_file()).read_text())
    data['camera']['encoding'] = encoding
    w = SimulatedWorld(parse_scenario(data, cfg), cfg)
    stop = w.scenario.tour[0]
    w.robot.x, w.robot.y, w.robot.yaw = float(stop.position[0]), float(stop.position[1]), float(stop.yaw)
    res = w.render_image()
    assert res.bayer is not None and res.bayer.shape == (w.camera.height, w.camera.width)
    decoded = image_to_gray(pixels_to_image(res.bayer, encoding, cfg.camera.frame, 0.0))
    assert decoded.bayer_pattern == encoding[len('bayer_'):-1]
    np.testing.assert_array_equal(decoded.mosaic, res.bayer)
    loc = MicLocalizer(cfg, w.camera)
    out = loc.process_image(decoded.gray, 1.0, w.base_transform(), mosaic=decoded.mosaic,
                            bayer_pattern=decoded.bayer_pattern)
    truth = dict(zip(w.channel_names, w.microphone_positions()))
    got = {m.name: m.position for m in out.located}
    assert set(got) == {'wireless_a', 'wireless_b'}
    for name, p in got.items():
        assert np.linalg.norm(p - truth[name]) < 0.02, name
