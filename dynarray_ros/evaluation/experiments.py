# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The paper's section IV experiments, simulated end to end through the code the nodes run.

Experiment A (two wireless microphones moved by hand): a robot stands still and watches a pair of
fiducial-tagged microphones that a person places at 5-9 pair positions per trial; 2 s of audio of an
FM-radio-like source are recorded at each position. An evidence grid is built from every combination of
3, 4 and 5 positions and the most likely source extracted. Because the log-odds evidence of independent
packets adds (``EvidenceGrid`` with no forgetting), each position's packets are fed through a
``SourceLocalizer`` once and its accumulated log-odds kept; a combination's grid is the sum of its
positions' grids, exactly what feeding all of its packets in sequence would give. The positions' summed
GCC-PHAT tables (``FloorReflection``) combine the same way, and the estimate is what
``SourceLocalizer.sources()`` returns for that evidence (``source_localization.refine_sources``).

Experiment B (two robot microphones plus two discovered wireless microphones): the wireless microphones
stand at arbitrary places within 3 m of the robot; the robot turns in place until it has seen both
(``discovery.DiscoveryController`` on rendered camera images), then records 10 packets at each of 4
locations, at two of them looking away from every wireless microphone and at two with at least one in
view. The same packets are localized with the wireless microphones and with the robot microphones alone.

Microphone positions come either from the camera (``variant='camera'``: images rendered by
``camera_renderer`` and processed by ``mic_localization.MicLocalizer``, the ``mic_localizer`` node's
core, with odometry-exact robot poses) or are known perfectly (``variant='known'``).

Acoustics (``acoustic_simulator``): shoebox room, RT60 0.35-0.45 s, the source at 65 dBA at the
microphones (``Levels.source_reference``), diffuse ventilation-like ambient noise at 49 dBA at the
microphones, robot ego-noise at 51 dBA at the robot microphones (experiment B), independent sensor noise
30 dB below the ambient. Levels are A-weighted (``a_weighted_level``) as the paper's dBA figures are.

All positions are in the world frame (the room's floor centre at the origin, z up), m.
"""

from dataclasses import dataclass, field, replace
import itertools
import math
import time
from typing import Dict, List, Optional

import numpy as np

from dynarray_ros.acoustics.floor_reflection import FloorReflection
from dynarray_ros.acoustics.source_extraction import extract_sources
from dynarray_ros.acoustics.source_localization import refine_sources, SourceLocalizer
from dynarray_ros.core.geometry import Transform
from dynarray_ros.core.microphone import KnownMicrophone
from dynarray_ros.core.spatial_grid import GridSpec
from dynarray_ros.evaluation.scenes import DEFAULT_GRID, EvaluationScene, location_packets, random_scene
from dynarray_ros.simulation.acoustic_simulator import AcousticScene, ShoeboxRoom, source_signal
from dynarray_ros.vision.discovery import DiscoveryController

VARIANTS = ('known', 'camera')
POSITIVE_RADIUS = 0.2       # m: the paper's 8 inches, the speaker's height
COMBINATION_SIZES = (3, 4, 5)
ACCEPTANCE = 0.8            # Table 1: the threshold accepting 80 % of the estimates


# ----------------------------------------------------------------------------------------------------------
# levels


def a_weighting_db(freqs_hz):
    """IEC 61672 A-weighting (dB) at ``freqs_hz`` (any shape, Hz); -inf at 0 Hz."""
    f2 = np.asarray(freqs_hz, dtype=float) ** 2
    with np.errstate(divide='ignore'):
        ra = (12194.0 ** 2 * f2 ** 2) / ((f2 + 20.6 ** 2) * np.sqrt((f2 + 107.7 ** 2) * (f2 + 737.9 ** 2))
                                         * (f2 + 12194.0 ** 2))
        return 20.0 * np.log10(ra) + 2.0


def a_weighted_level(x, sample_rate):
    """A-weighted mean power of signals ``x`` (..., n) in dB re unit mean square (one value per row)."""
    x = np.asarray(x, dtype=float)
    spec = np.fft.rfft(x, axis=-1)
    w = 10.0 ** (a_weighting_db(np.fft.rfftfreq(x.shape[-1], 1.0 / sample_rate)) / 10.0)
    p = np.abs(spec) ** 2 * w
    p[..., 1:-1] *= 2.0       # one-sided spectrum: interior bins stand for two
    power = p.sum(axis=-1) / x.shape[-1] ** 2
    return 10.0 * np.log10(np.maximum(power, 1e-300))


@dataclass
class Levels:
    """
    Sound levels in dBA (A-weighted dB SPL).

    Attributes
    ----------
    source_dba : float
        The source, where ``source_reference`` says.
    ambient_dba : float
        Diffuse ambient (ventilation) noise at the microphones.
    ego_dba : float or None
        Robot ego-noise at the robot microphones (None: none).
    sensor_below_ambient_db : float
        Independent microphone noise this many dB (unweighted) below the ambient.
    source_reference : {'microphones', '1m'}
        'microphones' (default): ``source_dba`` is the source's level (direct + reverberant) at the
        microphones, averaged in dB over the calibration microphones, so the A-weighted SNR there is
        ``source_dba - ambient_dba`` (16 dB: "SNR consistent with 65 dBA source vs ~49 dBA ambient");
        '1m': the direct sound 1 m from the source (microphones 5 m away then sit near 0 dB SNR).

    """

    source_dba: float = 65.0
    ambient_dba: float = 49.0
    ego_dba: Optional[float] = 51.0
    sensor_below_ambient_db: float = 30.0
    source_reference: str = 'microphones'


def build_acoustics(room, source_room, sample_rate, signal, levels, mics_room, ego_room=None,
                    n_robot_mics=0, seed=0):
    """
    Build an ``AcousticScene`` with the noise levels of ``levels`` (A-weighted, see ``Levels``).

    Parameters
    ----------
    room : ShoeboxRoom
        The room (its speed of sound is used).
    source_room : ndarray (3,)
        Source in room coordinates, m.
    sample_rate : float
        Hz.
    signal : ndarray (n,)
        Source signal (its pressure 1 m away).
    levels : Levels
        Target dBA levels.
    mics_room : ndarray (n_mics, 3)
        Microphones at which the ambient (and, for the first ``n_robot_mics``, the ego-noise) level is
        measured, room coordinates, m.
    ego_room : ndarray (3,) or None
        Ego-noise source position for that measurement, m.
    n_robot_mics : int
        The first rows of ``mics_room`` are robot microphones.
    seed : int
        Seed of the noise components.

    """
    ac = AcousticScene(room, source_room, sample_rate, signal, ambient_noise_db=0.0, seed=seed,
                       speed_of_sound=room.speed_of_sound)
    n = int(2 * sample_rate)
    if levels.source_reference == '1m':
        src_a = float(a_weighted_level(signal[:int(4 * sample_rate)], sample_rate))   # 0 dB model level
    elif levels.source_reference == 'microphones':
        at_mics = ac.render_components(mics_room, 1.0, n, include=('source',))['source']
        src_a = float(np.mean(a_weighted_level(at_mics, sample_rate)))
    else:
        raise ValueError(f"source_reference must be 'microphones' or '1m', got {levels.source_reference!r}")
    comps = ac.render_components(mics_room, 0.0, n, ego_noise_position=ego_room, unit=True,
                                 include=('ambient', 'ego'))
    amb_a = float(np.mean(a_weighted_level(comps['ambient'], sample_rate)))
    # model levels are dB re the source signal power: shift so the A-weighted differences are right
    ac.ambient_noise_db = levels.ambient_dba - levels.source_dba + src_a - amb_a
    if levels.ego_dba is not None and ego_room is not None and n_robot_mics > 0:
        ego_a = float(np.mean(a_weighted_level(comps['ego'][:n_robot_mics], sample_rate)))
        ac.ego_noise_db = levels.ego_dba - levels.source_dba + src_a - ego_a
    ac.sensor_noise_db = ac.ambient_noise_db - levels.sensor_below_ambient_db
    return ac


# ----------------------------------------------------------------------------------------------------------
# the camera


class CameraRig:
    """
    The robot camera of the array file rendering fiducials, and the visual localizer reading them.

    Parameters
    ----------
    config : ArrayConfig
        Camera mount (base <- optical), fiducial dictionary and size, microphones.
    camera : CameraModel or None
        Intrinsics (default: the simulator's 640 x 480, fx = fy = 520 px pinhole).
    seed : int
        Seed of the image noise and the static clutter backdrop.
    pixel_noise : float
        Grey-level read noise (std, 0..255), as the simulator's default.
    mic_timeout_s : float
        Tracker timeout of the localizer, s.

    """

    def __init__(self, config, camera=None, seed=0, pixel_noise=2.0, mic_timeout_s=2.0):
        from dynarray_ros.simulation.camera_renderer import RenderOptions
        from dynarray_ros.vision.camera_model import CameraModel
        from dynarray_ros.vision.mic_localization import MicLocalizer
        from dynarray_ros.vision.mic_tracking import TrackerSettings

        self.config = config
        if camera is None:
            K = np.array([[520.0, 0.0, 319.5], [0.0, 520.0, 239.5], [0.0, 0.0, 1.0]])
            camera = CameraModel(640, 480, K, np.zeros(5), 'plumb_bob', frame_id=config.camera.frame)
        self.camera = camera
        self.base_from_camera = config.camera.transform
        self.options = RenderOptions(samples_per_pixel=4, read_noise=pixel_noise / 255.0,
                                     background_seed=seed)
        self.rng = np.random.default_rng([seed, 0xCA3])
        self.localizer = MicLocalizer(config, camera=camera,
                                      tracker=TrackerSettings(mic_timeout_s=mic_timeout_s))
        self.fiducial_mics = {m.name: m for m in config.microphones if m.mount == 'fiducial'}
        self.n_images = 0
        self.seconds = 0.0

    def marker_pose_for(self, name, mic_position, face_towards, yaw_jitter=0.0):
        """
        Upright marker pose that puts microphone ``name`` at ``mic_position`` (3,) m, facing a point.

        Returns (rotation world <- marker (3, 3), marker centre (3,) m).
        """
        d = np.asarray(face_towards, float) - np.asarray(mic_position, float)
        yaw = math.atan2(d[1], d[0]) + yaw_jitter
        z = np.array([math.cos(yaw), math.sin(yaw), 0.0])
        y = np.array([0.0, 0.0, 1.0])
        R = np.column_stack([np.cross(y, z), y, z])
        offset = np.asarray(self.fiducial_mics[name].offset if self.fiducial_mics[name].offset is not None
                            else np.zeros(3), float)
        return R, np.asarray(mic_position, float) - R @ offset

    def camera_position(self, world_from_base):
        """World position (3,) m of the camera centre."""
        return world_from_base.compose(self.base_from_camera).translation

    def in_view(self, world_from_base, markers, margin_px=8.0, max_incidence_deg=65.0):
        """
        Names of the microphones whose whole marker projects into the image, facing the camera.

        ``markers``: dict name -> (rotation (3, 3), centre (3,)).
        """
        from dynarray_ros.vision.marker_pose import marker_object_points
        T_cw = world_from_base.compose(self.base_from_camera).inverse()
        cam_pos = self.camera_position(world_from_base)
        out = []
        for name, (R, p) in markers.items():
            size = float(self.fiducial_mics[name].size or self.config.fiducials.size)
            corners = marker_object_points(size) @ R.T + p
            pc = T_cw.apply(corners)
            if np.any(pc[:, 2] < 0.2):
                continue
            px = self.camera.project(pc)
            if (np.any(px < margin_px) or np.any(px[:, 0] > self.camera.width - margin_px)
                    or np.any(px[:, 1] > self.camera.height - margin_px)):
                continue
            to_cam = cam_pos - p
            cos_inc = float(R[:, 2] @ to_cam / np.linalg.norm(to_cam))
            if cos_inc < math.cos(math.radians(max_incidence_deg)):
                continue
            out.append(name)
        return out

    def observe(self, world_from_base, markers, stamp):
        """
        Render one image of ``markers`` (dict name -> (R, centre)) and run the localizer on it.

        Returns the ``mic_localization.ImageResult``.
        """
        from dynarray_ros.simulation.camera_renderer import MarkerPlacement, render_scene
        t0 = time.perf_counter()
        T_cw = world_from_base.compose(self.base_from_camera).inverse()
        placed = []
        for name, (R, p) in markers.items():
            m = self.fiducial_mics[name]
            size = float(m.size or self.config.fiducials.size)
            placed.append(MarkerPlacement(int(m.fiducial_id), T_cw.compose(Transform(R, p)), size))
        img = render_scene(self.camera, placed, self.config.fiducials.dictionary, self.options, self.rng)
        result = self.localizer.process_image(img.gray, stamp, world_from_base)
        self.n_images += 1
        self.seconds += time.perf_counter() - t0
        return result

    def known(self, stamp):
        """Wireless microphones the tracker knows at ``stamp`` (s): dict name -> KnownMicrophone."""
        return self.localizer.known(stamp)


def _pose(x, y, yaw):
    c, s = math.cos(yaw), math.sin(yaw)
    return Transform(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), np.array([x, y, 0.0]))


# ----------------------------------------------------------------------------------------------------------
# experiment A: two wireless microphones moved by hand


@dataclass
class HandTrial:
    """
    One trial of experiment A (world frame, m).

    Attributes
    ----------
    seed : int
    room_dimensions : ndarray (3,)
    rt60_s : float
    source_position : ndarray (3,)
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
        return np.array([-self.room_dimensions[0] / 2, -self.room_dimensions[1] / 2, 0.0])


def make_hand_trial(seed, config, rig=None, min_positions=5, max_positions=9, rt60_range=(0.35, 0.45),
                    sample_rate=11025.0, packet_samples=2048, seconds_per_position=2.0, grid=DEFAULT_GRID):
    """
    Draw an experiment-A trial from ``seed``.

    The robot stands 0.7-1.1 m from one wall facing into the room (yaw within 0.3 rad of the room's
    axis). The source (a loudspeaker) stands 1.5-3.5 m in front of the camera within 22 deg of its axis
    at 0.6-1.4 m height. At each of 5-9 pair positions the two microphones are put down anywhere the
    camera sees their whole markers (0.8-3.8 m from the camera, 0.25-1.8 m high, at least 0.4 m from the
    source, 0.5-2.5 m apart), markers facing the camera within +-30 deg.

    Parameters
    ----------
    seed : int
        Trial number (everything is drawn from it).
    config : ArrayConfig
        Needs two fiducial microphones (the first two are used).
    rig : CameraRig or None
        For the visibility test (a default one is made).
    min_positions, max_positions : int
        Range of the number of pair positions.
    rt60_range : (float, float)
        s.
    sample_rate : float
        Hz.
    packet_samples : int
        Samples per packet.
    seconds_per_position : float
        Audio recorded at each position, s (rounded up to whole packets).
    grid : GridSpec
        The source must lie 0.3 m inside it.

    Returns
    -------
    HandTrial

    """
    rng = np.random.default_rng([int(seed), 0xA11])
    rig = rig or CameraRig(config, seed=seed)
    names = [m.name for m in config.microphones if m.mount == 'fiducial'][:2]
    if len(names) < 2:
        raise ValueError('experiment A needs two fiducial microphones in the array file')
    dims = np.array([rng.uniform(6.0, 7.5), rng.uniform(6.0, 7.5), rng.uniform(2.7, 3.2)])
    half = dims[:2] / 2
    rt60 = float(rng.uniform(*rt60_range))
    yaw = float(rng.uniform(-0.3, 0.3))
    robot = (float(-half[0] + rng.uniform(0.7, 1.1)), float(rng.uniform(-0.8, 0.8)), yaw)
    T = _pose(*robot)
    cam = rig.camera_position(T)

    def inside(p, margin):
        return bool(np.all(np.abs(p[:2]) <= half - margin) and margin <= p[2] <= dims[2] - margin)

    for _ in range(10000):
        a = yaw + rng.uniform(-math.radians(22), math.radians(22))
        r = rng.uniform(1.5, 3.5)
        src = np.array([cam[0] + r * math.cos(a), cam[1] + r * math.sin(a), rng.uniform(0.6, 1.4)])
        if inside(src, 0.5) and np.all(src >= grid.min + 0.3) and np.all(src <= grid.max - 0.3):
            break
    else:
        raise RuntimeError(f'could not place the source of trial {seed}')
    n_pos = int(rng.integers(min_positions, max_positions + 1))
    positions, markers = [], []
    for _ in range(20000):
        mics = []
        for _k in range(2):
            a = yaw + rng.uniform(-math.radians(30), math.radians(30))
            r = rng.uniform(0.8, 3.8)
            mics.append(np.array([cam[0] + r * math.cos(a), cam[1] + r * math.sin(a),
                                  rng.uniform(0.25, 1.8)]))
        sep = np.linalg.norm(mics[0] - mics[1])
        if not 0.5 <= sep <= 2.5 or any(np.linalg.norm(m - src) < 0.4 for m in mics):
            continue
        if not all(inside(m, 0.3) for m in mics):
            continue
        mk = {n: rig.marker_pose_for(n, m, cam, rng.uniform(-0.5, 0.5)) for n, m in zip(names, mics)}
        # markers must not hide each other: keep their image footprints apart
        if len(rig.in_view(T, mk)) < 2 or _markers_overlap(rig, T, mk):
            continue
        positions.append(np.array(mics))
        markers.append(mk)
        if len(positions) == n_pos:
            break
    else:
        raise RuntimeError(f'could not place the microphone pairs of trial {seed}')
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


def _markers_overlap(rig, T, markers, pad_px=12.0):
    from dynarray_ros.vision.marker_pose import marker_object_points
    T_cw = T.compose(rig.base_from_camera).inverse()
    boxes = []
    for name, (R, p) in markers.items():
        size = float(rig.fiducial_mics[name].size or rig.config.fiducials.size) * 1.5  # with quiet zone
        px = rig.camera.project(T_cw.apply(marker_object_points(size) @ R.T + p))
        boxes.append((px.min(axis=0) - pad_px, px.max(axis=0) + pad_px))
    (a0, a1), (b0, b1) = boxes[:2]
    return bool(np.all(a0 < b1) and np.all(b0 < a1))


@dataclass
class CombinationResult:
    """
    One combined evidence grid of experiment A: which positions, the best cluster, its errors (m).

    ``estimate``: the best cluster's position after ``source_localization.refine_sources`` (the node's
    ``SourceLocalizer.sources()``); ``log_likelihood``: its cluster's ``L_c``; ``margin``: its score
    minus the best distinct competitor's (``SourceCluster.margin``); ``error_3d`` / ``error_2d``: 3D and
    horizontal distance of the estimate from the source; ``error_3d_centroid``: the same for the
    paper's estimate (the weighted centroid of the cluster with the largest ``L_c``, no refinement);
    ``error_plane`` / ``log_likelihood_plane``: the same combination localized in 2D, on a one-layer grid
    at the source's height (the paper's 2D localization), horizontal error and ``L_c``.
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

    Returns
    -------
    HandTrialResult

    """
    t_start = time.perf_counter()
    levels = levels or Levels(ego_dba=None)
    fs = float(config.sample_rate)
    n = int(config.packet_samples)
    c = float(config.speed_of_sound)
    room = ShoeboxRoom(trial.room_dimensions, trial.rt60_s, speed_of_sound=c, seed=trial.seed,
                       floor_reflection=floor_reflection)
    rng = np.random.default_rng([trial.seed, 0x516])
    sig = source_signal('radio', 30.0, fs, rng)
    o = trial.origin
    ac = build_acoustics(room, trial.source_position - o, fs, sig, levels, np.vstack(trial.positions) - o,
                         seed=trial.seed)
    T = _pose(*trial.robot_pose)
    names = list(trial.names)
    timings = {'render_audio': 0.0, 'camera': 0.0, 'localize': 0.0, 'combine': 0.0}
    rig = CameraRig(config, seed=trial.seed) if 'camera' in variants else None
    per_position = {v: [] for v in variants}
    counters = {v: {'packets_used': 0, 'packets_skipped': 0} for v in variants}
    recorded, cam_err = [], []
    locs = {v: SourceLocalizer(grid, fs, speed_of_sound=c, extract_every_packet=False) for v in variants}
    z = float(np.clip(trial.source_position[2], grid.min[2], grid.max[2]))
    plane = GridSpec(np.array([grid.min[0], grid.min[1], z]), np.array([grid.max[0], grid.max[1], z]),
                     grid.resolution)
    plane_locs = {v: SourceLocalizer(plane, fs, speed_of_sound=c, extract_every_packet=False)
                  for v in variants}
    per_position_plane = {v: [] for v in variants}
    floors = {v: [] for v in variants}
    floors_plane = {v: [] for v in variants}
    dt_img = 1.0 / 3.0
    for k, (mics, markers) in enumerate(zip(trial.positions, trial.markers)):
        t0 = 10.0 + k * trial.position_period_s
        ta = time.perf_counter()
        frames = ac.render(mics - o, t0, n * trial.packets_per_position)
        packets = frames.reshape(2, trial.packets_per_position, n).transpose(1, 0, 2).astype(np.float32)
        stamps = t0 + np.arange(trial.packets_per_position) * n / fs
        timings['render_audio'] += time.perf_counter() - ta
        known_per_packet = {}
        truth = {nm: KnownMicrophone(nm, i + 2, mics[i], 0.0) for i, nm in enumerate(names)}
        known_per_packet['known'] = [truth] * len(stamps)
        ok = True
        if rig is not None:
            tc = time.perf_counter()
            img_t = t0 - 1.0
            kp = []
            for s in stamps:
                while img_t <= s:
                    res = rig.observe(T, markers, img_t)
                    for loc in res.located:
                        i = names.index(loc.name)
                        cam_err.append(float(np.linalg.norm(loc.position - mics[i])))
                    img_t += dt_img
                kp.append(rig.known(s))
            known_per_packet['camera'] = kp
            ok = all(all(nm in kk for nm in names) for kk in kp)
            timings['camera'] += time.perf_counter() - tc
        if not ok:
            continue
        recorded.append(k)
        tl = time.perf_counter()
        for v in variants:
            loc, ploc = locs[v], plane_locs[v]
            loc.reset()
            ploc.reset()
            for s, fr, kn in zip(stamps, packets, known_per_packet[v]):
                r = loc.process_packet(fr, names, s, kn)
                ploc.process_packet(fr, names, s, kn)
                counters[v]['packets_used' if r.used else 'packets_skipped'] += 1
            per_position[v].append(loc.evidence.log_odds.copy())
            per_position_plane[v].append(ploc.evidence.log_odds.copy())
            floors[v].append(_copy_floor(loc.floor))
            floors_plane[v].append(_copy_floor(ploc.floor))
        timings['localize'] += time.perf_counter() - tl
    out = HandTrialResult(seed=trial.seed, n_positions=len(trial.positions), recorded_positions=recorded,
                          counters=counters, camera_errors=cam_err)
    tcmb = time.perf_counter()
    for v in variants:
        grids = per_position[v]
        for r in sizes:
            for combo in itertools.combinations(range(len(grids)), r):
                lo = np.sum([grids[i] for i in combo], axis=0)
                raw = extract_sources(grid, lo, locs[v].fraction)
                clusters = refine_sources(grid, lo, raw, _merge_floors([floors[v][i] for i in combo]))
                plo = np.sum([per_position_plane[v][i] for i in combo], axis=0)
                pclusters = refine_sources(plane, plo, extract_sources(plane, plo, locs[v].fraction),
                                           _merge_floors([floors_plane[v][i] for i in combo]))
                if pclusters:
                    ep = float(np.linalg.norm(pclusters[0].centroid[:2] - trial.source_position[:2]))
                    Lp = float(pclusters[0].log_likelihood)
                else:
                    ep, Lp = math.inf, -math.inf
                if not clusters:
                    est, L, e3, e2, nc, peak = None, -math.inf, math.inf, math.inf, 0, math.nan
                    margin, e3c, e2c = math.nan, math.inf, math.inf
                else:
                    best = clusters[0]
                    est = np.asarray(best.centroid, float)
                    L = float(best.log_likelihood)
                    margin = float(best.margin)
                    d = est - trial.source_position
                    e3, e2 = float(np.linalg.norm(d)), float(np.linalg.norm(d[:2]))
                    nc, peak = int(best.n_cells), float(lo[best.cell_indices].max())
                    dc = raw[0].centroid - trial.source_position
                    e3c, e2c = float(np.linalg.norm(dc)), float(np.linalg.norm(dc[:2]))
                out.combinations.append(CombinationResult(trial.seed, v, r, tuple(recorded[i] for i in combo),
                                                          est, L, e3, e2, nc, peak, len(clusters), ep, Lp,
                                                          margin, e3c, e2c))
    timings['combine'] = time.perf_counter() - tcmb
    timings['total'] = time.perf_counter() - t_start
    if rig is not None:
        timings['images'] = rig.n_images
    out.seconds = timings
    return out


# ----------------------------------------------------------------------------------------------------------
# experiment B: robot microphones + discovered wireless microphones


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
        T0 = _pose(x0, y0, 0.0)
        cam0 = rig.camera_position(T0)
        markers = {n: rig.marker_pose_for(n, p, cam0, rng.uniform(-0.4, 0.4))
                   for n, p in zip(names, scene.wireless_positions)}
        # each marker must be seen whole at its best heading from the first location
        if not all(name in rig.in_view(_pose(x0, y0, _bearing(cam0, markers[name][1])), {name: markers[name]})
                   for name in names):
            continue
        poses = np.array(scene.robot_poses, float)
        views = []
        for k in range(4):
            x, y, _ = poses[k]
            best = None
            for name in names:
                yaw = _bearing(rig.camera_position(_pose(x, y, 0.0)), markers[name][1])
                if name in rig.in_view(_pose(x, y, yaw), {name: markers[name]}):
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
                if not rig.in_view(_pose(x, y, yaw), markers):
                    yaw = views[k][1]
            else:
                yaw = _away_heading(rig, x, y, markers)
                if yaw is None:
                    ok = False
                    break
            poses[k, 2] = yaw
            in_view.append(rig.in_view(_pose(x, y, yaw), markers))
        if not ok:
            continue
        start_yaw = float(rng.uniform(-math.pi, math.pi))
        return DiscoveryTrial(scene=replace(scene, robot_poses=poses), markers=markers, start_yaw=start_yaw,
                              in_view=in_view, draws=draw + 1)
    raise RuntimeError(f'no experiment-B scene fitted in {max_draws} draws from seed {seed}')


def _robot_mics(config):
    return {m.name: tuple(float(v) for v in m.position) for m in config.microphones if m.mount == 'robot'}


def _bearing(cam, target):
    return math.atan2(target[1] - cam[1], target[0] - cam[0])


def _away_heading(rig, x, y, markers, margin=math.radians(15)):
    """Heading (rad) showing no marker, as far from every marker's bearing as possible; None if none."""
    cam = rig.camera_position(_pose(x, y, 0.0))
    bearings = [_bearing(cam, p) for _, p in markers.values()]
    cands = np.linspace(-math.pi, math.pi, 72, endpoint=False)
    score = [min(abs((c - b + math.pi) % (2 * math.pi) - math.pi) for b in bearings) for c in cands]
    order = np.argsort(score)[::-1]
    for i in order:
        if score[i] < math.radians(32) + margin:
            return None
        if not rig.in_view(_pose(x, y, float(cands[i])), markers, margin_px=-200.0, max_incidence_deg=90.0):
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
    seconds : dict

    """

    seed: int
    errors: Dict[str, tuple] = field(default_factory=dict)
    discovery: dict = field(default_factory=dict)
    in_view: list = field(default_factory=list)
    camera_errors: dict = field(default_factory=dict)
    counters: dict = field(default_factory=dict)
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
        res = rig.observe(_pose(x, y, yaw), trial.markers, t)
        ctl.saw([n for n, tr in res.tracks.items() if tr is not None], t)
        t += dt
        yaw = yaw + w * dt
        w = ctl.update(t, yaw)
    return ctl.report().to_dict(), t, yaw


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

    Returns
    -------
    DiscoveryTrialResult

    """
    t_start = time.perf_counter()
    levels = levels or Levels()
    scene = trial.scene
    fs = float(scene.sample_rate)
    room = ShoeboxRoom(scene.room_dimensions, scene.rt60_s, speed_of_sound=scene.speed_of_sound,
                       seed=scene.seed, floor_reflection=floor_reflection)
    rng = np.random.default_rng([scene.seed, 0x519])
    duration = scene.n_locations * scene.location_period_s + 2.0
    sig = source_signal(scene.source_kind, duration, fs, rng)
    n_r = len(scene.robot_microphones)
    ac = build_acoustics(room, scene.to_room(scene.source_position), fs, sig, levels,
                         scene.to_room(scene.mic_positions(0)), scene.to_room(scene.ego_position(0)),
                         n_robot_mics=n_r, seed=scene.seed)
    timings = {'render_audio': 0.0, 'camera': 0.0, 'localize': 0.0}
    out = DiscoveryTrialResult(seed=scene.seed, in_view=trial.in_view)
    configs = [v for v in variants] + (['robot_only'] if robot_only else [])
    locs = {v: SourceLocalizer(grid, fs, speed_of_sound=scene.speed_of_sound, extract_every_packet=False)
            for v in configs}
    rig = None
    t_offset = 0.0
    if 'camera' in variants:
        tc = time.perf_counter()
        rig = CameraRig(config, seed=scene.seed, mic_timeout_s=1e6)
        report, t_end, _ = discover(rig, trial)
        t_offset = t_end + 5.0   # the recordings start after the turn (the robot drives to its locations)
        disc_err = {}
        for name, km in rig.known(t_end).items():
            i = scene.wireless_names.index(name)
            disc_err[name] = float(np.linalg.norm(km.position - scene.wireless_positions[i]))
        report['position_errors'] = disc_err
        out.discovery = report
        timings['camera'] += time.perf_counter() - tc
    dt_img = 1.0 / 3.0
    for k in range(scene.n_locations):
        ta = time.perf_counter()
        stamps, packets = location_packets(scene, ac, k)
        timings['render_audio'] += time.perf_counter() - ta
        robot_known = {n: km for n, km in scene.known_microphones(k, use_wireless=False).items()}
        truth = scene.known_microphones(k, use_wireless=True)
        x, y, yaw = scene.robot_poses[k]
        T = _pose(x, y, yaw)
        camera_known = []
        if rig is not None:
            tc = time.perf_counter()
            img_t = stamps[0] + t_offset
            for s in stamps:
                while img_t <= s + t_offset:
                    rig.observe(T, trial.markers, img_t)
                    img_t += dt_img
                kn = dict(robot_known)
                kn.update(rig.known(s + t_offset))
                camera_known.append(kn)
            timings['camera'] += time.perf_counter() - tc
        tl = time.perf_counter()
        for v in configs:
            for j, (s, fr) in enumerate(zip(stamps, packets)):
                kn = {'known': truth, 'robot_only': robot_known}.get(v) or camera_known[j]
                locs[v].process_packet(fr, scene.channel_names, s, kn)
        timings['localize'] += time.perf_counter() - tl
    if rig is not None:
        for name, km in rig.known(t_offset + 1e3).items():
            i = scene.wireless_names.index(name)
            out.camera_errors[name] = float(np.linalg.norm(km.position - scene.wireless_positions[i]))
        timings['images'] = rig.n_images
    for v in configs:
        clusters = locs[v].sources()
        out.counters[v] = locs[v].counters
        if not clusters:
            out.errors[v] = (math.inf, math.inf, -math.inf)
            continue
        d = clusters[0].centroid - scene.source_position
        out.errors[v] = (float(np.linalg.norm(d)), float(np.linalg.norm(d[:2])),
                         float(clusters[0].log_likelihood))
    timings['total'] = time.perf_counter() - t_start
    out.seconds = timings
    return out


# ----------------------------------------------------------------------------------------------------------
# statistics


def acceptance_threshold(log_likelihoods, fraction=ACCEPTANCE):
    """
    Return the largest ``L_c`` threshold accepting at least ``fraction`` of the estimates (L >= it).

    Parameters
    ----------
    log_likelihoods : array_like (n,)
        ``L_c`` of every estimate.
    fraction : float
        In (0, 1].

    """
    L = np.sort(np.asarray(log_likelihoods, float))[::-1]
    if L.size == 0:
        return math.nan
    k = max(1, int(math.ceil(float(fraction) * L.size - 1e-9)))
    return float(L[k - 1])


def threshold_curves(log_likelihoods, errors, thresholds, radius=POSITIVE_RADIUS):
    """
    Figure 5's curves over ``thresholds`` (m,).

    Returns dict of arrays (m,): 'accepted' (fraction of estimates with L >= threshold), 'mean_error'
    (m, over the accepted; NaN when none), 'positive' and 'negative' (fractions of all estimates that
    are accepted and within / beyond ``radius`` m of the truth: the paper's ROC axes).
    """
    L = np.asarray(log_likelihoods, float)
    e = np.asarray(errors, float)
    n = max(L.size, 1)
    out = {k: [] for k in ('accepted', 'mean_error', 'positive', 'negative')}
    for t in thresholds:
        acc = L >= t
        out['accepted'].append(acc.sum() / n)
        out['mean_error'].append(float(e[acc].mean()) if acc.any() else math.nan)
        out['positive'].append(np.sum(acc & (e <= radius)) / n)
        out['negative'].append(np.sum(acc & (e > radius)) / n)
    return {k: np.array(v, float) for k, v in out.items()}


def summarize_hand(results, variants=VARIANTS, sizes=COMBINATION_SIZES, fraction=ACCEPTANCE):
    """
    Table 1 rows from experiment-A results (list of HandTrialResult).

    Returns list of dict: variant, positions, grids, threshold (L_c accepting ``fraction``), accepted,
    mean_3d / mean_2d (m, 3D grid, 3D and horizontal error at that threshold), mean_plane (m, the 2D
    grid at the source height, at its own 80 % threshold ``threshold_plane``), mean_3d_all / mean_2d_all
    / mean_plane_all (m, every estimate), median_3d_all, within_0.2 (fraction of all 3D estimates within
    0.2 m); with the ambiguity margin (``CombinationResult.margin``) as the acceptance statistic
    instead of ``L_c``: threshold_margin, mean_3d_margin, mean_2d_margin (m); the paper's estimate (the
    unrefined weighted centroid, ranked by ``L_c``) at the same ``L_c`` threshold: mean_3d_centroid,
    mean_2d_centroid (m).
    """
    rows = []
    combos = [c for r in results for c in r.combinations]
    for v in variants:
        for size in sizes:
            cs = [c for c in combos if c.variant == v and c.n_positions == size]
            if not cs:
                continue
            L = np.array([c.log_likelihood for c in cs])
            e3 = np.array([c.error_3d for c in cs])
            e2 = np.array([c.error_2d for c in cs])
            thr = acceptance_threshold(L, fraction)
            acc = L >= thr
            M = np.array([c.margin if math.isfinite(c.margin) else -math.inf for c in cs])
            thr_m = acceptance_threshold(M, fraction)
            acc_m = M >= thr_m
            e3c = np.array([c.error_3d_centroid for c in cs])
            e2c = np.array([c.error_2d_centroid for c in cs])
            Lp = np.array([c.log_likelihood_plane for c in cs])
            ep = np.array([c.error_plane for c in cs])
            thr_p = acceptance_threshold(Lp, fraction)
            acc_p = Lp >= thr_p
            rows.append({'variant': v, 'positions': size, 'grids': len(cs), 'threshold': thr,
                         'accepted': float(acc.mean()), 'mean_3d': float(e3[acc].mean()),
                         'mean_2d': float(e2[acc].mean()), 'mean_plane': float(ep[acc_p].mean()),
                         'threshold_plane': thr_p, 'mean_plane_all': float(ep.mean()),
                         'mean_3d_all': float(e3.mean()),
                         'mean_2d_all': float(e2.mean()), 'median_3d_all': float(np.median(e3)),
                         'within_0.2': float(np.mean(e3 <= POSITIVE_RADIUS)),
                         'threshold_margin': thr_m, 'mean_3d_margin': float(e3[acc_m].mean()),
                         'mean_2d_margin': float(e2[acc_m].mean()),
                         'mean_3d_centroid': float(e3c[acc].mean()),
                         'mean_2d_centroid': float(e2c[acc].mean())})
    return rows


def summarize_discovery(results, configurations=('known', 'camera', 'robot_only')):
    """
    Experiment-B rows from a list of DiscoveryTrialResult.

    Returns list of dict: configuration, trials, mean_3d, median_3d, max_3d, mean_2d (m).
    """
    rows = []
    for v in configurations:
        e = np.array([r.errors[v][0] for r in results if v in r.errors])
        e2 = np.array([r.errors[v][1] for r in results if v in r.errors])
        if e.size == 0:
            continue
        rows.append({'configuration': v, 'trials': int(e.size), 'mean_3d': float(e.mean()),
                     'median_3d': float(np.median(e)), 'max_3d': float(e.max()), 'mean_2d': float(e2.mean())})
    return rows
