# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Experiment A of the paper (section IV.A): two wireless microphones moved by hand in front of a robot.

A robot stands still and watches a pair of fiducial-tagged microphones that a person places at 5-9 pair
positions per trial; 2 s of audio of an FM-radio-like source are recorded at each position. An evidence
grid is built from every combination of 3, 4 and 5 positions and the most likely source extracted.
Because the log-odds evidence of independent packets adds (``EvidenceGrid`` with no forgetting), each
position's packets are fed through a ``SourceLocalizer`` once and its accumulated log-odds kept; a
combination's grid is the sum of its positions' grids, exactly what feeding all of its packets in
sequence would give. The positions' summed GCC-PHAT tables (``FloorReflection``) combine the same way,
and the estimate is what ``SourceLocalizer.sources()`` returns for that evidence and floor store
(``source_refinement.refine_sources`` of its clusters and peak candidates).
"""

# experiment A: two wireless microphones moved by hand


from dataclasses import dataclass, field
import itertools
import math
import time
from typing import Dict, List, Optional

import numpy as np

from dynarray_ros.acoustics.floor_reflection import FloorReflection
from dynarray_ros.acoustics.source_extraction import extract_sources
from dynarray_ros.acoustics.source_localization import SourceLocalizer
from dynarray_ros.core.microphone import KnownMicrophone
from dynarray_ros.core.spatial_grid import GridSpec
from dynarray_ros.evaluation.experiments import CameraRig, localizer_settings, markers_overlap, VARIANTS
from dynarray_ros.evaluation.scenes import DEFAULT_GRID, draw_room, robot_pose, room_origin
from dynarray_ros.evaluation.sound_levels import build_acoustics, Levels
from dynarray_ros.simulation.room_acoustics import ShoeboxRoom
from dynarray_ros.simulation.source_signals import source_signal

COMBINATION_SIZES = (3, 4, 5)
#: tries at placing the source, and the microphone pairs, before a trial's seed is given up
SOURCE_TRIES = 10000
PAIR_TRIES = 20000
#: the camera sees the markers at 3 images per second, from 1 s before each recording
IMAGE_PERIOD_S = 1.0 / 3.0
IMAGE_LEAD_S = 1.0
#: the first recording starts at this time, s
FIRST_RECORDING_S = 10.0


@dataclass
class HandTrial:
    """
    One trial of experiment A (world frame, m).

    Attributes
    ----------
    seed : int
    room_dimensions : ndarray (3,)
        Room size, m.
    rt60_s : float
        Reverberation time, s.
    source_position : ndarray (3,)
        The loudspeaker, m.
    robot_pose : (float, float, float)
        Base x, y (m) and yaw (rad); the robot stands still.
    positions : list of ndarray (2, 3)
        True microphone positions of each pair position (rows: wireless_a, wireless_b).
    markers : list of dict
        Per position: name -> (rotation world <- marker (3, 3), marker centre (3,)).
    names : list of str
    packets_per_position : int
    position_period_s : float
        Time between the starts of two consecutive recordings (the person moves the microphones).

    """

    seed: int
    room_dimensions: np.ndarray
    rt60_s: float
    source_position: np.ndarray
    robot_pose: tuple
    positions: list
    markers: list
    names: list
    packets_per_position: int = 11
    position_period_s: float = 12.0

    @property
    def origin(self):
        """World position (3,) m of the room's minimum corner."""
        return room_origin(self.room_dimensions)


def _inside(dims, p, margin):
    """Whether ``p`` (3,) m of the world frame lies ``margin`` m inside the room of size ``dims``."""
    half = dims[:2] / 2
    return bool(np.all(np.abs(p[:2]) <= half - margin) and margin <= p[2] <= dims[2] - margin)


def _place_source(rng, seed, dims, yaw, cam, grid):
    """Place the loudspeaker 1.5-3.5 m in front of the camera within 22 deg of its axis, 0.6-1.4 m high."""
    for _ in range(SOURCE_TRIES):
        a = yaw + rng.uniform(-math.radians(22), math.radians(22))
        r = rng.uniform(1.5, 3.5)
        src = np.array([cam[0] + r * math.cos(a), cam[1] + r * math.sin(a), rng.uniform(0.6, 1.4)])
        if _inside(dims, src, 0.5) and np.all(src >= grid.min + 0.3) and np.all(src <= grid.max - 0.3):
            return src
    raise RuntimeError(f'could not place the source of trial {seed}')


def _place_pairs(rng, seed, rig, names, dims, robot, src, n_pos):
    """``n_pos`` microphone pair positions the camera sees whole: (positions, markers) lists."""
    T = robot_pose(*robot)
    cam = rig.camera_position(T)
    yaw = robot[2]
    positions, markers = [], []
    for _ in range(PAIR_TRIES):
        mics = []
        for _k in range(2):
            a = yaw + rng.uniform(-math.radians(30), math.radians(30))
            r = rng.uniform(0.8, 3.8)
            mics.append(np.array([cam[0] + r * math.cos(a), cam[1] + r * math.sin(a),
                                  rng.uniform(0.25, 1.8)]))
        sep = np.linalg.norm(mics[0] - mics[1])
        if not 0.5 <= sep <= 2.5 or any(np.linalg.norm(m - src) < 0.4 for m in mics):
            continue
        if not all(_inside(dims, m, 0.3) for m in mics):
            continue
        mk = {n: rig.marker_pose_for(n, m, cam, rng.uniform(-0.5, 0.5)) for n, m in zip(names, mics)}
        # markers must not hide each other: keep their image footprints apart
        if len(rig.in_view(T, mk)) < 2 or markers_overlap(rig, T, mk):
            continue
        positions.append(np.array(mics))
        markers.append(mk)
        if len(positions) == n_pos:
            return positions, markers
    raise RuntimeError(f'could not place the microphone pairs of trial {seed}')


def make_hand_trial(seed, config, rig=None, min_positions=5, max_positions=9, rt60_range=(0.35, 0.45),
                    sample_rate=11025.0, packet_samples=2048, seconds_per_position=2.0, grid=DEFAULT_GRID):
    """
    Draw an experiment-A trial from ``seed``.

    The robot stands 0.7-1.1 m from one wall facing into the room (yaw within 0.3 rad of the room's
    axis). The source (a loudspeaker) stands 1.5-3.5 m in front of the camera within 22 deg of its axis
    at 0.6-1.4 m height. At each of 5-9 pair positions the two microphones are put down anywhere the
    camera sees their whole markers (0.8-3.8 m from the camera, 0.25-1.8 m high, at least 0.4 m from the
    source, 0.5-2.5 m apart), markers facing the camera within +-30 deg.

    ``seed`` draws everything; ``config`` needs two fiducial microphones (the first two are used);
    ``rig`` (CameraRig) serves the visibility test (default: a new one); ``min_positions`` ..
    ``max_positions`` is the range of pair positions; ``rt60_range`` s; ``sample_rate`` Hz;
    ``packet_samples`` per packet; ``seconds_per_position`` of audio at each position (rounded up to
    whole packets); the source lies 0.3 m inside ``grid``.  Returns a ``HandTrial``.
    """
    rng = np.random.default_rng([int(seed), 0xA11])
    rig = rig or CameraRig(config, seed=seed)
    names = [m.name for m in config.microphones if m.mount == 'fiducial'][:2]
    if len(names) < 2:
        raise ValueError('experiment A needs two fiducial microphones in the array file')
    dims, rt60 = draw_room(rng, rt60_range)
    half = dims[:2] / 2
    yaw = float(rng.uniform(-0.3, 0.3))
    robot = (float(-half[0] + rng.uniform(0.7, 1.1)), float(rng.uniform(-0.8, 0.8)), yaw)
    cam = rig.camera_position(robot_pose(*robot))
    src = _place_source(rng, seed, dims, yaw, cam, grid)
    n_pos = int(rng.integers(min_positions, max_positions + 1))
    positions, markers = _place_pairs(rng, seed, rig, names, dims, robot, src, n_pos)
    return HandTrial(seed=int(seed), room_dimensions=dims, rt60_s=rt60, source_position=src, robot_pose=robot,
                     positions=positions, markers=markers, names=names,
                     packets_per_position=int(math.ceil(seconds_per_position * sample_rate / packet_samples)))


def _copy_floor(floor):
    out = FloorReflection(floor.floor_height, floor.speed_of_sound, max_geometries=floor.max_geometries,
                          image_separation=floor.image_separation)
    out.extend(floor)
    return out


def _merge_floors(floors):
    """One store of all the positions' tables (one geometry per position: nothing is dropped)."""
    out = FloorReflection(floors[0].floor_height, floors[0].speed_of_sound,
                          max_geometries=max(1, sum(f.n_geometries for f in floors)),
                          image_separation=floors[0].image_separation)
    for f in floors:
        out.extend(f)
    return out


@dataclass
class CombinationResult:
    """
    One combined evidence grid of experiment A: which positions, the best cluster, its errors (m).

    ``estimate``: the best cluster's position after ``source_refinement.refine_sources`` (the node's
    ``SourceLocalizer.sources()``); ``log_likelihood``: its cluster's ``L_c``; ``margin``: its score
    minus the best distinct competitor's (``SourceCluster.margin``); ``error_3d`` / ``error_2d``: 3D and
    horizontal distance of the estimate from the source; ``error_3d_centroid``: the same for the
    paper's estimate (the weighted centroid of the cluster with the largest ``L_c``, no refinement);
    ``error_plane`` / ``log_likelihood_plane``: the same combination localized in 2D, on a one-layer grid
    at the source's height (the paper's 2D localization), horizontal error and ``L_c``;
    ``further_sources``: the sources explaining away listed besides the first (``acoustics.explaining_away``;
    a trial has one source, so each is a false one).
    """

    trial: int
    variant: str
    n_positions: int
    positions: tuple
    estimate: Optional[np.ndarray]
    log_likelihood: float
    error_3d: float
    error_2d: float
    n_cells: int = 0
    peak_log_odds: float = math.nan
    n_clusters: int = 0
    error_plane: float = math.inf
    log_likelihood_plane: float = -math.inf
    margin: float = math.nan
    error_3d_centroid: float = math.inf
    error_2d_centroid: float = math.inf
    further_sources: int = 0


@dataclass
class HandTrialResult:
    """Everything a trial of experiment A produced (per variant: combinations, counters, timings)."""

    seed: int
    n_positions: int
    recorded_positions: List[int]
    combinations: List[CombinationResult] = field(default_factory=list)
    counters: Dict[str, dict] = field(default_factory=dict)
    camera_errors: List[float] = field(default_factory=list)   # per located microphone, m
    seconds: Dict[str, float] = field(default_factory=dict)


class _PositionEvidence:
    """
    One variant's evidence of every recorded position, on the 3D grid and on the source-height plane.

    Each position's packets go through a fresh evidence grid (the localizers are reset per position);
    its log-odds and floor-reflection tables are kept, so that any combination of positions is their sum.
    """

    def __init__(self, grid, plane, fs, c, settings):
        self.loc = SourceLocalizer(grid, fs, speed_of_sound=c, **settings)
        self.plane_loc = SourceLocalizer(plane, fs, speed_of_sound=c, **settings)
        self.log_odds, self.plane_log_odds, self.floors, self.plane_floors = [], [], [], []
        self.counters = {'packets_used': 0, 'packets_skipped': 0}

    def add_position(self, names, stamps, packets, known_per_packet):
        """Localize one position's packets (``known_per_packet``: a dict per packet); keep its evidence."""
        self.loc.reset()
        self.plane_loc.reset()
        for s, fr, kn in zip(stamps, packets, known_per_packet):
            r = self.loc.process_packet(fr, names, s, kn)
            self.plane_loc.process_packet(fr, names, s, kn)
            self.counters['packets_used' if r.used else 'packets_skipped'] += 1
        self.log_odds.append(self.loc.evidence.log_odds.copy())
        self.plane_log_odds.append(self.plane_loc.evidence.log_odds.copy())
        self.floors.append(_copy_floor(self.loc.floor))
        self.plane_floors.append(_copy_floor(self.plane_loc.floor))

    def combination(self, trial, variant, combo, recorded):
        """Localize the positions ``combo`` (indices into the recorded ones)."""
        grid = self.loc.grid
        fraction = self.loc.extraction.cluster_fraction
        lo = np.sum([self.log_odds[i] for i in combo], axis=0)
        raw = extract_sources(grid, lo, fraction)
        clusters = self.loc.sources(lo, _merge_floors([self.floors[i] for i in combo]))
        report = self.loc.last_explaining_away
        plo = np.sum([self.plane_log_odds[i] for i in combo], axis=0)
        pclusters = self.plane_loc.sources(plo, _merge_floors([self.plane_floors[i] for i in combo]))
        truth = trial.source_position
        if pclusters:
            ep = float(np.linalg.norm(pclusters[0].centroid[:2] - truth[:2]))
            Lp = float(pclusters[0].log_likelihood)
        else:
            ep, Lp = math.inf, -math.inf
        out = CombinationResult(trial.seed, variant, len(combo), tuple(recorded[i] for i in combo), None,
                                -math.inf, math.inf, math.inf, 0, math.nan, len(clusters), ep, Lp,
                                further_sources=0 if report is None else report.found)
        if clusters:
            best = clusters[0]
            d = np.asarray(best.centroid, float) - truth
            dc = raw[0].centroid - truth
            out.estimate = np.asarray(best.centroid, float)
            out.log_likelihood, out.margin = float(best.log_likelihood), float(best.margin)
            out.error_3d, out.error_2d = float(np.linalg.norm(d)), float(np.linalg.norm(d[:2]))
            out.n_cells, out.peak_log_odds = int(best.n_cells), float(lo[best.cell_indices].max())
            out.error_3d_centroid = float(np.linalg.norm(dc))
            out.error_2d_centroid = float(np.linalg.norm(dc[:2]))
        return out


def _source_plane(grid, trial):
    """One-layer grid at the source's height (the paper's 2D localization)."""
    z = float(np.clip(trial.source_position[2], grid.min[2], grid.max[2]))
    return GridSpec(np.array([grid.min[0], grid.min[1], z]), np.array([grid.max[0], grid.max[1], z]),
                    grid.resolution)


def _camera_known(rig, trial, k, stamps, cam_err):
    """
    Return what the camera's tracker knows at each packet of position ``k``: one dict per stamp.

    The images of the position (``IMAGE_PERIOD_S`` apart from ``IMAGE_LEAD_S`` before the recording) are
    rendered and processed; each located microphone's error from the truth (m) is appended to ``cam_err``.
    """
    mics, markers = trial.positions[k], trial.markers[k]
    T = robot_pose(*trial.robot_pose)
    img_t = stamps[0] - IMAGE_LEAD_S
    out = []
    for s in stamps:
        while img_t <= s:
            res = rig.observe(T, markers, img_t)
            for loc in res.located:
                i = trial.names.index(loc.name)
                cam_err.append(float(np.linalg.norm(loc.position - mics[i])))
            img_t += IMAGE_PERIOD_S
        out.append(rig.known(s))
    return out


def _trial_acoustics(trial, config, levels, floor_reflection):
    """Build the trial's acoustic scene (room coordinates) with the noise levels of ``levels``."""
    fs = float(config.sample_rate)
    c = float(config.speed_of_sound)
    room = ShoeboxRoom(trial.room_dimensions, trial.rt60_s, speed_of_sound=c, seed=trial.seed,
                       floor_reflection=floor_reflection)
    rng = np.random.default_rng([trial.seed, 0x516])
    sig = source_signal('radio', 30.0, fs, rng)
    o = trial.origin
    return build_acoustics(room, trial.source_position - o, fs, sig, levels, np.vstack(trial.positions) - o,
                           seed=trial.seed)


def _position_packets(trial, config, acoustic, k):
    """Stamps (m,) s and packets (m, 2, n) float32 recorded at pair position ``k``."""
    fs = float(config.sample_rate)
    n = int(config.packet_samples)
    t0 = FIRST_RECORDING_S + k * trial.position_period_s
    m = trial.packets_per_position
    frames = acoustic.render(trial.positions[k] - trial.origin, t0, n * m)
    packets = frames.reshape(2, m, n).transpose(1, 0, 2).astype(np.float32)
    return t0 + np.arange(m) * n / fs, packets


def run_hand_trial(trial, config, variants=VARIANTS, sizes=COMBINATION_SIZES, grid=DEFAULT_GRID,
                   levels=None, floor_reflection=None):
    """
    Record one experiment-A trial and localize from every combination of ``sizes`` positions.

    For ``'camera'`` the localizer's tracker (2 s timeout, as the node's default) loses the microphones
    while the person moves them and finds them again at the next position from 3 images per second
    starting 1 s before the recording. A position where the camera did not know both microphones for
    every packet is not recorded (the paper: "when one microphone was poorly visible to the camera, audio
    was not recorded") and is left out of both variants. ``floor_reflection``: the floor's pressure
    reflection coefficient (`ShoeboxRoom`; None = the walls', an ideal mirror of the room's absorption).
    The localizers take the array file's ``tuning`` (``experiments.localizer_settings(config)``): a
    user who sets, e.g., ``refinement.image_weight`` for a carpet is evaluated with it.

    Returns
    -------
    HandTrialResult

    """
    t_start = time.perf_counter()
    timings = {'render_audio': 0.0, 'camera': 0.0, 'localize': 0.0, 'combine': 0.0}
    acoustic = _trial_acoustics(trial, config, levels or Levels(ego_dba=None), floor_reflection)
    names = list(trial.names)
    rig = CameraRig(config, seed=trial.seed) if 'camera' in variants else None
    plane = _source_plane(grid, trial)
    settings = localizer_settings(config)
    evidence = {v: _PositionEvidence(grid, plane, float(config.sample_rate), float(config.speed_of_sound),
                                     settings)
                for v in variants}
    recorded, cam_err = [], []
    for k, mics in enumerate(trial.positions):
        ta = time.perf_counter()
        stamps, packets = _position_packets(trial, config, acoustic, k)
        timings['render_audio'] += time.perf_counter() - ta
        truth = {nm: KnownMicrophone(nm, i + 2, mics[i], 0.0) for i, nm in enumerate(names)}
        known_per_packet = {'known': [truth] * len(stamps)}
        if rig is not None:
            tc = time.perf_counter()
            known_per_packet['camera'] = _camera_known(rig, trial, k, stamps, cam_err)
            timings['camera'] += time.perf_counter() - tc
            if not all(all(nm in kk for nm in names) for kk in known_per_packet['camera']):
                continue
        recorded.append(k)
        tl = time.perf_counter()
        for v in variants:
            evidence[v].add_position(names, stamps, packets, known_per_packet[v])
        timings['localize'] += time.perf_counter() - tl
    out = HandTrialResult(seed=trial.seed, n_positions=len(trial.positions), recorded_positions=recorded,
                          counters={v: evidence[v].counters for v in variants}, camera_errors=cam_err)
    tcmb = time.perf_counter()
    for v in variants:
        for r in sizes:
            for combo in itertools.combinations(range(len(recorded)), r):
                out.combinations.append(evidence[v].combination(trial, v, combo, recorded))
    timings['combine'] = time.perf_counter() - tcmb
    timings['total'] = time.perf_counter() - t_start
    if rig is not None:
        timings['images'] = rig.n_images
    out.seconds = timings
    return out
