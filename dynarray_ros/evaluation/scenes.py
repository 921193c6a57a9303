# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Random evaluation scenes of the paper's section IV.B: robot microphones plus wireless microphones.

A scene is a reverberant shoebox room with one sound source, a robot that records at several locations
(its microphones move with it, its ego-noise too) and wireless microphones that stay where they were
placed, within a few metres of the robot's first location. Everything a scene contains is drawn from one
integer seed, so scene ``i`` is the same on every machine.

World frame: the room's floor centre is the origin (x, y horizontal, z up), so the array file's default
grid ``[-3, 3] x [-3, 3] x [0, 3]`` m covers the middle of the room; the acoustic model works in room
coordinates (minimum corner at 0), ``EvaluationScene.to_room`` converts.
"""

from dataclasses import dataclass, field, replace
import math
import time
from typing import Dict, List, Optional

import numpy as np

from dynarray_ros.acoustics.ego_noise import EgoNoise
from dynarray_ros.acoustics.source_extraction import ExtractionSettings
from dynarray_ros.acoustics.source_localization import SourceLocalizer
from dynarray_ros.acoustics.stop_turns import StopTurns
from dynarray_ros.core.geometry import Transform
from dynarray_ros.core.microphone import KnownMicrophone, robot_and_wireless
from dynarray_ros.core.spatial_grid import GridSpec
from dynarray_ros.simulation.acoustic_simulator import AcousticScene, perturb_positions
from dynarray_ros.simulation.room_acoustics import ShoeboxRoom
from dynarray_ros.simulation.source_signals import source_signal

# the robot microphones and the ego-noise source in the base frame, m (as in config/array.yaml and the
# default simulation scenario)
ROBOT_MICROPHONES = {'robot_left': (0.0, 0.15, 1.2), 'robot_right': (0.0, -0.15, 1.2)}
EGO_NOISE_OFFSET = (-0.2, 0.0, 0.4)
DEFAULT_GRID = GridSpec(np.array([-3.0, -3.0, 0.0]), np.array([3.0, 3.0, 3.0]), 0.1)
#: room sizes drawn (m): an office or lab room like the paper's
ROOM_LENGTH_RANGE = (6.0, 7.5)
ROOM_HEIGHT_RANGE = (2.7, 3.2)
#: tries at placing the robot locations, and the wireless microphones, before a seed is given up
PLACEMENT_TRIES = 10000
#: audio recorded after the last location starts, s (the source signal covers it)
RECORDING_TAIL_S = 2.0


def room_origin(room_dimensions):
    """World position (3,) m of the minimum corner of a room of size ``room_dimensions`` (3,) m."""
    return np.array([-room_dimensions[0] / 2, -room_dimensions[1] / 2, 0.0])


def robot_pose(x, y, yaw):
    """``world <- base`` transform of a robot at ``x``, ``y`` (m) heading ``yaw`` (rad) on the floor."""
    c, s = math.cos(yaw), math.sin(yaw)
    return Transform(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), np.array([x, y, 0.0]))


def draw_room(rng, rt60_range):
    """Room size (3,) m and RT60 (s, uniform in ``rt60_range``) drawn from ``rng``, in that order."""
    dims = np.array([rng.uniform(*ROOM_LENGTH_RANGE), rng.uniform(*ROOM_LENGTH_RANGE),
                     rng.uniform(*ROOM_HEIGHT_RANGE)])
    return dims, float(rng.uniform(*rt60_range))


@dataclass
class EvaluationScene:
    """
    One random scene (all positions in the world frame, m; see the module docstring).

    Attributes
    ----------
    seed : int
    room_dimensions : ndarray (3,)
        m.
    rt60_s : float
        s.
    source_position : ndarray (3,)
    source_kind : str
        ``source_signals.source_signal`` kind.
    robot_poses : ndarray (n_locations, 3)
        Robot base x (m), y (m) and yaw (rad) at each recording location.
    robot_microphones : dict
        name -> base-frame position (3,) m.
    wireless_names : list of str
    wireless_positions : ndarray (n_wireless, 3)
        True positions.
    wireless_reported : ndarray (n_wireless, 3)
        Positions as the visual localizer reports them (true + Gaussian error of ``wireless_sigma``).
    wireless_sigma : float
        m, per axis.
    robot_sigma : float
        Position uncertainty claimed for the robot microphones, m.
    snr_db : float
        Mean SNR over the microphones at the first location, dB.
    grid : GridSpec
    sample_rate : float
        Hz.
    packet_samples : int
    packets_per_location : int
    location_period_s : float
        Time between the starts of the recordings at consecutive locations, s (the robot moves between).
    speed_of_sound : float
        m/s.
    ego_noise_offset : ndarray (3,)
        Base-frame position of the robot's ego-noise source, m.
    ego_to_ambient_db : float or None
        Ego-noise level over the ambient level at the robot microphones, dB (None: no ego-noise).

    """

    seed: int
    room_dimensions: np.ndarray
    rt60_s: float
    source_position: np.ndarray
    source_kind: str
    robot_poses: np.ndarray
    robot_microphones: Dict[str, tuple]
    wireless_names: List[str]
    wireless_positions: np.ndarray
    wireless_reported: np.ndarray
    wireless_sigma: float
    robot_sigma: float
    snr_db: float
    grid: GridSpec
    sample_rate: float = 11025.0
    packet_samples: int = 2048
    packets_per_location: int = 10
    location_period_s: float = 3.0
    speed_of_sound: float = 343.0
    ego_noise_offset: np.ndarray = field(default_factory=lambda: np.array(EGO_NOISE_OFFSET))
    ego_to_ambient_db: Optional[float] = None

    @property
    def n_locations(self):
        """Number of recording locations of the robot."""
        return len(self.robot_poses)

    @property
    def channel_names(self):
        """Channel names in recording order: robot microphones first, then the wireless ones."""
        return list(self.robot_microphones) + list(self.wireless_names)

    @property
    def origin(self):
        """World position (3,) m of the room's minimum corner."""
        return room_origin(self.room_dimensions)

    def to_room(self, points):
        """World points (n, 3) m -> room coordinates (n, 3) m."""
        return np.asarray(points, float) - self.origin

    def base_to_world(self, k, points_base):
        """Map base-frame points (n, 3) m to the world at location ``k``: (n, 3) m."""
        return self.robot_pose(k).apply(np.atleast_2d(np.asarray(points_base, float)))

    def robot_mic_positions(self, k):
        """World positions (n_robot, 3) m of the robot microphones at location ``k``."""
        return self.base_to_world(k, np.array(list(self.robot_microphones.values()), float))

    def mic_positions(self, k):
        """Return the true world positions (n_channels, 3) m of all microphones at location ``k``."""
        return np.vstack([self.robot_mic_positions(k), self.wireless_positions])

    def ego_noise(self) -> EgoNoise:
        """Return the robot's ego-noise source and microphones (base frame), as the localizer knows them."""
        return EgoNoise(self.robot_microphones, self.ego_noise_offset)

    def ego_position(self, k):
        """World position (3,) m of the ego-noise source at location ``k``."""
        return self.base_to_world(k, self.ego_noise_offset)[0]

    def known_microphones(self, k, use_wireless=True):
        """
        Microphones known at location ``k``, as the localizer receives them.

        Robot microphones at their (exact) forward-kinematics positions with ``robot_sigma``; wireless
        microphones at their reported positions with ``wireless_sigma`` when ``use_wireless``.

        Returns
        -------
        dict
            name -> ``core.microphone.KnownMicrophone``.

        """
        wireless = []
        if use_wireless:
            n_r = len(self.robot_microphones)
            wireless = [KnownMicrophone(name, n_r + j, self.wireless_reported[j], self.wireless_sigma)
                        for j, name in enumerate(self.wireless_names)]
        return self.known_with_wireless(k, wireless)

    def known_with_wireless(self, k, wireless):
        """
        Return the robot microphones at location ``k`` (as `known_microphones` places them) plus ``wireless``.

        ``wireless`` is an iterable of ``core.microphone.KnownMicrophone`` (world frame), e.g. what a
        camera's tracker knows; the rule is ``core.microphone.robot_and_wireless``. Returns name ->
        KnownMicrophone, robot microphones first.
        """
        robot = [(name, i, p) for i, (name, p) in enumerate(self.robot_microphones.items())]
        return robot_and_wireless(robot, self.robot_pose(k), self.robot_sigma, wireless)

    def robot_pose(self, k):
        """World <- base ``core.geometry.Transform`` at location ``k`` (planar: x, y, yaw)."""
        x, y, yaw = self.robot_poses[k]
        return robot_pose(x, y, yaw)


def _uniform_xy(rng, half, margin):
    return rng.uniform(-half + margin, half - margin)


def random_scene(seed, n_locations=4, n_wireless=2, rt60_range=(0.3, 0.5), snr_db=10.0, grid=DEFAULT_GRID,
                 wireless_radius=3.0, wireless_sigma=0.0, robot_sigma=0.0, source_kind=None,
                 robot_microphones=None, packets_per_location=10, ego_to_ambient_db=None):
    """
    Draw an evaluation scene from ``seed``.

    Room 6-7.5 m x 6-7.5 m x 2.7-3.2 m with RT60 uniform in ``rt60_range``; the source anywhere in the
    grid at 0.5-2 m height, 0.3 m inside the grid and 0.5 m from the walls; the robot at ``n_locations``
    random poses (0.8 m from walls, 1 m from the source and from each other, random heading); the wireless
    microphones 0.5-``wireless_radius`` m (horizontally) from the first robot location at 0.4-1.6 m height,
    0.5 m from the source and each other; the source signal alternates 'radio' (even seeds) and 'speech'.

    Parameters
    ----------
    seed : int
        Scene number.
    n_locations, n_wireless : int
        Robot recording locations and wireless microphones.
    rt60_range : (float, float)
        s.
    snr_db : float
        Mean SNR at the microphones of the first location, dB.
    grid : GridSpec
        World grid the source must lie in.
    wireless_radius : float
        m.
    wireless_sigma, robot_sigma : float
        Position error of the wireless microphones (applied to their reported positions, and claimed as
        their uncertainty) and the uncertainty claimed for the robot microphones, m. The default 0: known
        positions; ``bench/accuracy.py`` also runs 0.01 and 0.02 m.
    source_kind : str or None
        Override the source signal kind.
    robot_microphones : dict or None
        name -> base-frame position (3,) m; default ``ROBOT_MICROPHONES``.
    packets_per_location : int
        Packets recorded at each location.
    ego_to_ambient_db : float or None
        Robot ego-noise level over the ambient at the robot microphones, dB (the paper measured 51 dBA
        ego-noise against ~49 dBA ambient: +2); None leaves ego-noise out.

    Returns
    -------
    EvaluationScene

    """
    rng = np.random.default_rng([int(seed), 0x5CE7E])
    dims, rt60 = draw_room(rng, rt60_range)
    half = dims[:2] / 2
    lo = np.maximum(grid.min[:2] + 0.3, -half + 0.5)
    hi = np.minimum(grid.max[:2] - 0.3, half - 0.5)
    src = np.array([rng.uniform(lo[0], hi[0]), rng.uniform(lo[1], hi[1]), rng.uniform(0.5, 2.0)])
    poses = _place_robot(rng, seed, half, src, n_locations)
    wireless = _place_wireless(rng, seed, half, src, poses, n_wireless, wireless_radius)
    reported = perturb_positions(wireless, wireless_sigma, rng)
    kind = source_kind or ('radio' if int(seed) % 2 == 0 else 'speech')
    return EvaluationScene(
        seed=int(seed), room_dimensions=dims, rt60_s=rt60, source_position=src, source_kind=kind,
        robot_poses=poses, robot_microphones=dict(robot_microphones or ROBOT_MICROPHONES),
        wireless_names=['wireless_%s' % chr(ord('a') + j) for j in range(n_wireless)],
        wireless_positions=wireless, wireless_reported=reported, wireless_sigma=float(wireless_sigma),
        robot_sigma=float(robot_sigma), snr_db=float(snr_db), grid=grid,
        packets_per_location=int(packets_per_location),
        ego_to_ambient_db=None if ego_to_ambient_db is None else float(ego_to_ambient_db))


def _place_robot(rng, seed, half, src, n_locations):
    """Robot poses (n_locations, 3): 0.8 m from the walls, 1 m from the source and each other."""
    poses = []
    for _ in range(PLACEMENT_TRIES):
        xy = np.array([_uniform_xy(rng, half[0], 0.8), _uniform_xy(rng, half[1], 0.8)])
        if np.linalg.norm(xy - src[:2]) < 1.0 or any(np.linalg.norm(xy - p[:2]) < 1.0 for p in poses):
            continue
        poses.append(np.array([xy[0], xy[1], rng.uniform(-math.pi, math.pi)]))
        if len(poses) == n_locations:
            return np.array(poses)
    raise RuntimeError('could not place %d robot locations in scene %d' % (n_locations, seed))


def _place_wireless(rng, seed, half, src, poses, n_wireless, radius):
    """Wireless microphones (n_wireless, 3): 0.5-``radius`` m from the first robot location (module doc)."""
    wireless = []
    for _ in range(PLACEMENT_TRIES):
        r = rng.uniform(0.5, radius)
        a = rng.uniform(-math.pi, math.pi)
        p = np.array([poses[0, 0] + r * math.cos(a), poses[0, 1] + r * math.sin(a), rng.uniform(0.4, 1.6)])
        if np.any(np.abs(p[:2]) > half - 0.3) or np.linalg.norm(p - src) < 0.5:
            continue
        if any(np.linalg.norm(p[:2] - q[:2]) < 0.4 for q in poses):   # not on the robot's spot
            continue
        if any(np.linalg.norm(p - q) < 0.5 for q in wireless):
            continue
        wireless.append(p)
        if len(wireless) == n_wireless:
            return np.array(wireless).reshape(-1, 3)
    raise RuntimeError('could not place %d wireless microphones in scene %d' % (n_wireless, seed))


def with_stop_turns(scene, turns: StopTurns):
    """
    Return ``scene`` with the robot turning in place at each stop as ``turns`` plans it.

    Each stop becomes ``turns.settings.headings`` consecutive locations at the same place, at the
    headings ``turns.headings(yaw)`` of the stop's own heading, sharing the stop's packets and
    recording time (``turns.packets_per_heading``; the split must be even, one
    ``packets_per_location`` serves every location). Everything else (room, source, microphones) is
    the same scene; with one heading the scene itself is returned.
    """
    if turns.settings.headings == 1:
        return scene
    split = turns.packets_per_heading(scene.packets_per_location)
    if len(set(split)) != 1:
        raise ValueError(f'{scene.packets_per_location} packets per stop do not split evenly between '
                         f'{turns.settings.headings} headings')
    poses = [(x, y, yaw) for x, y, stop_yaw in scene.robot_poses for yaw in turns.headings(stop_yaw)]
    return replace(scene, robot_poses=np.array(poses, float), packets_per_location=split[0],
                   location_period_s=scene.location_period_s / turns.settings.headings)


def scene_room(scene, floor_reflection=None):
    """Return the scene's ``ShoeboxRoom`` (room coordinates); ``floor_reflection`` as ``ShoeboxRoom``'s."""
    return ShoeboxRoom(scene.room_dimensions, scene.rt60_s, speed_of_sound=scene.speed_of_sound,
                       seed=scene.seed, floor_reflection=floor_reflection)


def scene_signal(scene):
    """Return the scene's source signal (n,), long enough for every location's recording."""
    rng = np.random.default_rng([scene.seed, 0x519])
    duration = scene.n_locations * scene.location_period_s + RECORDING_TAIL_S
    return source_signal(scene.source_kind, duration, scene.sample_rate, rng)


def build_acoustic_scene(scene, sensor_to_ambient_db=-30.0, room=None):
    """
    Build the acoustic model of a scene, with its noise calibrated.

    ``room``: the room model (default ``scene_room(scene)``); any object with ``ShoeboxRoom``'s
    ``speed_of_sound``, ``contains`` and ``impulse_response``, e.g. another simulator's
    (``bench/pra_rooms.py``).

    Ambient noise is diffuse 'ventilation' noise; the robot's ego-noise (when
    ``scene.ego_to_ambient_db`` is set) that many dB above the ambient level at the robot microphones;
    sensor noise ``sensor_to_ambient_db`` relative to the ambient; then all of them are scaled together to
    give ``scene.snr_db`` on average over the microphones at the first location.

    Returns
    -------
    AcousticScene
        In room coordinates (use ``scene.to_room``).

    """
    room = scene_room(scene) if room is None else room
    acoustic = AcousticScene(room, scene.to_room(scene.source_position), scene.sample_rate,
                             scene_signal(scene), ambient_noise_db=0.0, speed_of_sound=scene.speed_of_sound,
                             seed=scene.seed)
    mics = scene.to_room(scene.mic_positions(0))
    ego = scene.to_room(scene.ego_position(0))
    n_r = len(scene.robot_microphones)
    if scene.ego_to_ambient_db is not None:
        unit = acoustic.component_powers(mics, ego, unit=True, duration_s=2.0)
        ratio = np.mean(unit['ambient'][:n_r]) / np.mean(unit['ego'][:n_r])
        acoustic.ego_noise_db = float(10 * np.log10(ratio) + scene.ego_to_ambient_db)
    acoustic.sensor_noise_db = float(sensor_to_ambient_db)
    acoustic.set_noise_for_snr(mics, scene.snr_db, ego)
    return acoustic


def location_packets(scene, acoustic, k):
    """
    Render the packets recorded at location ``k``.

    Returns
    -------
    stamps : ndarray (packets_per_location,)
        Time of each packet's first sample, s.
    packets : ndarray (packets_per_location, n_channels, packet_samples) float32
        Channels in ``scene.channel_names`` order.

    """
    n = scene.packet_samples
    m = scene.packets_per_location
    t0 = k * scene.location_period_s
    frames = acoustic.render(scene.to_room(scene.mic_positions(k)), t0, n * m,
                             ego_noise_position=scene.to_room(scene.ego_position(k)))
    packets = frames.reshape(frames.shape[0], m, n).transpose(1, 0, 2).astype(np.float32)
    stamps = t0 + np.arange(m) * n / scene.sample_rate
    return stamps, packets


def record_scene(scene, acoustic=None):
    """
    Render every packet of a scene.

    Returns
    -------
    list of (location index, stamps (m,), packets (m, n_channels, packet_samples) float32)

    """
    acoustic = acoustic if acoustic is not None else build_acoustic_scene(scene)
    return [(k,) + location_packets(scene, acoustic, k) for k in range(scene.n_locations)]


@dataclass
class LocalizationResult:
    """
    Outcome of localizing one scene's source.

    Attributes
    ----------
    estimate : ndarray (3,) or None
        Centroid of the most likely cluster, world frame, m (None when nothing was extracted).
    error : float
        3D distance from the true source, m (inf without an estimate).
    error_2d : float
        Horizontal distance, m.
    log_likelihood : float
        ``L_c`` of the best cluster.
    n_clusters : int
    packets_used : int
    seconds : float
        Processing time of all packets (not rendering), s.
    localizer : SourceLocalizer or None
        The localizer, when kept (``keep_localizer``).
    clusters : tuple of SourceCluster
        Every entry of its ``sources()`` after the last packet, best first.

    """

    estimate: object
    error: float
    error_2d: float
    log_likelihood: float
    n_clusters: int
    packets_used: int
    seconds: float
    localizer: object = None
    clusters: tuple = ()


def localize_scene(scene, recordings, use_wireless=True, keep_localizer=False, **settings):
    """
    Feed a scene's packets to a fresh ``SourceLocalizer`` and compare its best source with the truth.

    Parameters
    ----------
    scene : EvaluationScene
        The scene (truth, and which microphones are known where).
    recordings : list
        ``record_scene`` output.
    use_wireless : bool
        False: only the robot microphones are known (the robot-only baseline).
    keep_localizer : bool
        Return the localizer (with its evidence grid) in the result.
    **settings
        Settings of ``SourceLocalizer`` (``likelihood``, ``evidence``, ``refinement``: its settings
        dataclasses; ``ego_noise``: default the scene's, ``scene.ego_noise()``, which the robot knows
        whether or not the scene renders it); extraction runs once, after the last packet.

    Returns
    -------
    LocalizationResult

    """
    settings.setdefault('ego_noise', scene.ego_noise())
    loc = SourceLocalizer(scene.grid, scene.sample_rate, speed_of_sound=scene.speed_of_sound,
                          extraction=ExtractionSettings(every_packet=False), **settings)
    names = scene.channel_names
    t0 = time.perf_counter()
    for k, stamps, packets in recordings:
        known = scene.known_microphones(k, use_wireless)
        for stamp, frames in zip(stamps, packets):
            loc.process_packet(frames, names, stamp, known)
    clusters = loc.sources()
    seconds = time.perf_counter() - t0
    used = loc.counters['packets_used']
    if not clusters:
        return LocalizationResult(None, math.inf, math.inf, -math.inf, 0, used, seconds,
                                  loc if keep_localizer else None)
    best = clusters[0]
    d = best.centroid - scene.source_position
    return LocalizationResult(np.asarray(best.centroid, float), float(np.linalg.norm(d)),
                              float(np.linalg.norm(d[:2])), float(best.log_likelihood), len(clusters), used,
                              seconds, loc if keep_localizer else None, tuple(clusters))
