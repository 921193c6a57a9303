# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Experiment B of the paper (section IV.B): two robot microphones plus two discovered wireless microphones.

The wireless microphones stand at arbitrary places within 3 m of the robot; the robot turns in place
until it has seen both (``discovery.DiscoveryController`` on rendered camera images), then records 10
packets at each of 4 locations, at two of them looking away from every wireless microphone and at two
with at least one in view. The same packets are localized with the wireless microphones and with the
robot microphones alone.
"""

from dataclasses import dataclass, field, replace
import math
import time
from typing import Dict

import numpy as np

from dynarray_ros.acoustics.source_localization import SourceLocalizer
from dynarray_ros.evaluation.experiments import bearing, CameraRig, localizer_settings, VARIANTS
from dynarray_ros.evaluation.scenes import (DEFAULT_GRID, EvaluationScene, location_packets, random_scene,
                                            robot_pose, scene_room, scene_signal, with_stop_turns)
from dynarray_ros.evaluation.sound_levels import build_acoustics, Levels
from dynarray_ros.vision.discovery import DiscoveryController

#: the camera takes 3 images per second during the discovery turn and at the recording locations
IMAGE_PERIOD_S = 1.0 / 3.0
#: the recordings start this long after the discovery turn ends (the robot drives to its locations), s
DRIVE_TO_FIRST_LOCATION_S = 5.0
#: a heading with no marker in view keeps every marker's bearing at least this far (rad), plus a margin
AWAY_MIN_ANGLE = math.radians(32)
#: headings tried for a view with no marker: one every 5 degrees
AWAY_CANDIDATES = 72


@dataclass
class DiscoveryTrial:
    """
    One trial of experiment B.

    Attributes
    ----------
    scene : scenes.EvaluationScene
        Room, source, robot locations (yaw chosen for the views below), wireless microphones (true
        positions; ``wireless_reported`` equal to them).
    markers : dict
        name -> (rotation world <- marker (3, 3), marker centre (3,)); the markers face the first location.
    start_yaw : float
        Heading (rad) at the first location when the discovery turn starts.
    in_view : list of list of str
        Wireless microphones whose marker the camera sees at each recording location.
    draws : int
        Scenes drawn from ``scenes.random_scene`` before one fitted (see ``make_discovery_trial``).

    """

    scene: EvaluationScene
    markers: dict
    start_yaw: float
    in_view: list
    draws: int = 1


def make_discovery_trial(seed, config, rig=None, rt60_range=(0.35, 0.45), max_draws=200):
    """
    Draw an experiment-B trial.

    The room, source, 4 robot locations and 2 wireless microphones (0.5-3 m from the first location)
    come from ``scenes.random_scene``; the markers are put up facing the first location (yaw within
    +-0.4 rad). A scene is used when, from the first location, a turn of the camera can show each whole
    marker (the paper's robot found both); otherwise the next sub-seed is drawn (the count is kept in
    ``draws``). At the recording locations the robot's heading is chosen so that two locations (the
    first and the one with the best view) show at least one marker and two show none (the paper's
    "twice without any visible microphones, and twice with at least one").
    """
    rig = rig or CameraRig(config, seed=seed)
    names = [m.name for m in config.microphones if m.mount == 'fiducial'][:2]
    for draw in range(max_draws):
        sub = int(seed) * 1000 + draw
        scene = random_scene(sub, n_locations=4, n_wireless=2, rt60_range=rt60_range, wireless_sigma=0.0,
                             source_kind='radio', robot_microphones=_robot_mics(config),
                             packets_per_location=10)
        scene = replace(scene, wireless_names=list(names))
        rng = np.random.default_rng([sub, 0xB0B])
        x0, y0, _ = scene.robot_poses[0]
        T0 = robot_pose(x0, y0, 0.0)
        cam0 = rig.camera_position(T0)
        markers = {n: rig.marker_pose_for(n, p, cam0, rng.uniform(-0.4, 0.4))
                   for n, p in zip(names, scene.wireless_positions)}
        # each marker must be seen whole at its best heading from the first location
        if not all(name in rig.in_view(robot_pose(x0, y0, bearing(cam0, markers[name][1])),
                                       {name: markers[name]}) for name in names):
            continue
        poses = np.array(scene.robot_poses, float)
        views = []
        for k in range(4):
            x, y, _ = poses[k]
            best = None
            for name in names:
                yaw = bearing(rig.camera_position(robot_pose(x, y, 0.0)), markers[name][1])
                if name in rig.in_view(robot_pose(x, y, yaw), {name: markers[name]}):
                    dist = np.linalg.norm(markers[name][1][:2] - np.array([x, y]))
                    if best is None or dist < best[0]:
                        best = (dist, yaw)
            views.append(best)
        others = [k for k in range(1, 4) if views[k] is not None]
        if views[0] is None or not others:
            continue
        view_locs = {0, min(others, key=lambda k: views[k][0])}
        ok = True
        in_view = []
        for k in range(4):
            x, y, _ = poses[k]
            if k in view_locs:
                yaw = views[k][1] + rng.uniform(-0.25, 0.25)
                if not rig.in_view(robot_pose(x, y, yaw), markers):
                    yaw = views[k][1]
            else:
                yaw = _away_heading(rig, x, y, markers)
                if yaw is None:
                    ok = False
                    break
            poses[k, 2] = yaw
            in_view.append(rig.in_view(robot_pose(x, y, yaw), markers))
        if not ok:
            continue
        start_yaw = float(rng.uniform(-math.pi, math.pi))
        return DiscoveryTrial(scene=replace(scene, robot_poses=poses), markers=markers, start_yaw=start_yaw,
                              in_view=in_view, draws=draw + 1)
    raise RuntimeError(f'no experiment-B scene fitted in {max_draws} draws from seed {seed}')


def turning_trial(trial, turns, rig):
    """
    Return ``trial`` with the robot turning in place at each stop as ``turns`` (``StopTurns``) plans it.

    The stops become ``scenes.with_stop_turns`` locations; ``in_view`` is that of each heading (``rig``:
    a ``CameraRig`` of the trial's array). With one heading per stop the trial itself is returned.
    """
    scene = with_stop_turns(trial.scene, turns)
    if scene is trial.scene:
        return trial
    in_view = [rig.in_view(scene.robot_pose(k), trial.markers) for k in range(scene.n_locations)]
    return replace(trial, scene=scene, in_view=in_view)


def _robot_mics(config):
    return {m.name: tuple(float(v) for v in m.position) for m in config.microphones if m.mount == 'robot'}


def _away_heading(rig, x, y, markers, margin=math.radians(15)):
    """Heading (rad) showing no marker, as far from every marker's bearing as possible; None if none."""
    cam = rig.camera_position(robot_pose(x, y, 0.0))
    bearings = [bearing(cam, p) for _, p in markers.values()]
    cands = np.linspace(-math.pi, math.pi, AWAY_CANDIDATES, endpoint=False)
    score = [min(abs((c - b + math.pi) % (2 * math.pi) - math.pi) for b in bearings) for c in cands]
    order = np.argsort(score)[::-1]
    for i in order:
        if score[i] < AWAY_MIN_ANGLE + margin:
            return None
        # no marker even partly in the image, at any incidence
        if not rig.in_view(robot_pose(x, y, float(cands[i])), markers, margin_px=-200.0,
                           max_incidence_deg=90.0):
            return float(cands[i])
    return None


@dataclass
class DiscoveryTrialResult:
    """
    Experiment-B outcome of one trial.

    Attributes
    ----------
    seed : int
    errors : dict
        Configuration ('known', 'camera', 'robot_only') -> (3D error m, 2D error m, L_c).
    discovery : dict
        ``DiscoveryReport.to_dict()`` of the turn, plus the discovered positions' errors (m).
    in_view : list of list of str
    camera_errors : dict
        name -> distance (m) of the position used at the end of the trial from the truth.
    further_sources : dict
        Configuration -> sources explaining away listed besides the first (one source: each a false one).
    seconds : dict

    """

    seed: int
    errors: Dict[str, tuple] = field(default_factory=dict)
    discovery: dict = field(default_factory=dict)
    in_view: list = field(default_factory=list)
    camera_errors: dict = field(default_factory=dict)
    counters: dict = field(default_factory=dict)
    further_sources: dict = field(default_factory=dict)
    seconds: dict = field(default_factory=dict)


def discover(rig, trial, angular_speed=0.5, image_rate=3.0, timeout_s=60.0):
    """
    Turn in place at the first location until the camera has seen every wireless microphone.

    The ``DiscoveryController`` (the ``mic_discovery`` node's logic) commands the turn rate; the robot
    integrates it between images; every image is rendered and run through the rig's localizer, whose
    newly located microphones are reported to the controller. Returns (report dict, end time s, end yaw).
    """
    x, y, _ = trial.scene.robot_poses[0]
    names = list(trial.markers)
    ctl = DiscoveryController(names, angular_speed=angular_speed, grace_s=0.0, timeout_s=timeout_s)
    t, yaw = 0.0, trial.start_yaw
    dt = 1.0 / image_rate
    w = ctl.update(t, yaw)
    while not ctl.done:
        res = rig.observe(robot_pose(x, y, yaw), trial.markers, t)
        ctl.saw([n for n, tr in res.tracks.items() if tr is not None], t)
        t += dt
        yaw = yaw + w * dt
        w = ctl.update(t, yaw)
    return ctl.report().to_dict(), t, yaw


def _trial_acoustics(scene, levels, floor_reflection):
    """Build the scene's acoustic model (room coordinates) with the noise levels of ``levels``."""
    return build_acoustics(scene_room(scene, floor_reflection), scene.to_room(scene.source_position),
                           float(scene.sample_rate), scene_signal(scene), levels,
                           scene.to_room(scene.mic_positions(0)), scene.to_room(scene.ego_position(0)),
                           n_robot_mics=len(scene.robot_microphones), seed=scene.seed)


def _discovered(rig, trial, out):
    """Run the discovery turn, record its report and position errors in ``out``; the recordings' offset s."""
    scene = trial.scene
    report, t_end, _ = discover(rig, trial)
    disc_err = {}
    for name, km in rig.known(t_end).items():
        i = scene.wireless_names.index(name)
        disc_err[name] = float(np.linalg.norm(km.position - scene.wireless_positions[i]))
    report['position_errors'] = disc_err
    out.discovery = report
    return t_end + DRIVE_TO_FIRST_LOCATION_S


def _camera_known(rig, trial, k, stamps, t_offset):
    """Microphones known at each packet of location ``k`` with the camera's wireless ones: list of dicts."""
    scene = trial.scene
    T = scene.robot_pose(k)
    img_t = stamps[0] + t_offset
    out = []
    for s in stamps:
        while img_t <= s + t_offset:
            rig.observe(T, trial.markers, img_t)
            img_t += IMAGE_PERIOD_S
        out.append(scene.known_with_wireless(k, rig.known(s + t_offset).values()))
    return out


def _best_errors(loc, source):
    """(3D error m, 2D error m, L_c) of the best source of ``loc`` (inf, inf, -inf without one)."""
    clusters = loc.sources()
    if not clusters:
        return (math.inf, math.inf, -math.inf)
    d = clusters[0].centroid - source
    return (float(np.linalg.norm(d)), float(np.linalg.norm(d[:2])), float(clusters[0].log_likelihood))


def run_discovery_trial(trial, config, variants=VARIANTS, grid=DEFAULT_GRID, levels=None, robot_only=True,
                        floor_reflection=None):
    """
    Record one experiment-B trial and localize its source with and without the wireless microphones.

    ``'known'``: the wireless microphones at their true positions from the start; ``'camera'``: the
    discovery turn's camera estimates, kept for the whole trial (the paper: once discovered, a
    microphone is known), refined by the sightings at the locations where a marker is in view (the
    tracker's timeout is longer than the trial); ``'robot_only'``: the two robot microphones alone.
    Robot microphone positions come from the (exact) robot pose with ``scene.robot_sigma``.
    ``floor_reflection``: the floor's pressure reflection coefficient (`ShoeboxRoom`; None = the walls').
    The localizers take the array file's ``tuning`` (``experiments.localizer_settings(config)``).

    Returns
    -------
    DiscoveryTrialResult

    """
    t_start = time.perf_counter()
    scene = trial.scene
    acoustic = _trial_acoustics(scene, levels or Levels(), floor_reflection)
    timings = {'render_audio': 0.0, 'camera': 0.0, 'localize': 0.0}
    out = DiscoveryTrialResult(seed=scene.seed, in_view=trial.in_view)
    configs = [v for v in variants] + (['robot_only'] if robot_only else [])
    settings = localizer_settings(config)
    locs = {v: SourceLocalizer(grid, float(scene.sample_rate), speed_of_sound=scene.speed_of_sound,
                               **settings) for v in configs}
    rig = None
    t_offset = 0.0
    if 'camera' in variants:
        tc = time.perf_counter()
        rig = CameraRig(config, seed=scene.seed, mic_timeout_s=1e6)
        t_offset = _discovered(rig, trial, out)
        timings['camera'] += time.perf_counter() - tc
    for k in range(scene.n_locations):
        ta = time.perf_counter()
        stamps, packets = location_packets(scene, acoustic, k)
        timings['render_audio'] += time.perf_counter() - ta
        known = {'robot_only': scene.known_microphones(k, use_wireless=False),
                 'known': scene.known_microphones(k, use_wireless=True)}
        camera_known = []
        if rig is not None:
            tc = time.perf_counter()
            camera_known = _camera_known(rig, trial, k, stamps, t_offset)
            timings['camera'] += time.perf_counter() - tc
        tl = time.perf_counter()
        for v in configs:
            for j, (s, fr) in enumerate(zip(stamps, packets)):
                kn = known.get(v) or camera_known[j]
                locs[v].process_packet(fr, scene.channel_names, s, kn)
        timings['localize'] += time.perf_counter() - tl
    if rig is not None:
        for name, km in rig.known(t_offset + 1e3).items():
            i = scene.wireless_names.index(name)
            out.camera_errors[name] = float(np.linalg.norm(km.position - scene.wireless_positions[i]))
        timings['images'] = rig.n_images
    for v in configs:
        out.errors[v] = _best_errors(locs[v], scene.source_position)
        report = locs[v].last_explaining_away
        out.further_sources[v] = 0 if report is None else report.found
        out.counters[v] = locs[v].counters
    timings['total'] = time.perf_counter() - t_start
    out.seconds = timings
    return out
