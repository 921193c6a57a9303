# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Simulated scenes for the simulator node and the demo: room, source, wireless microphones, robot tour.

A scenario file (YAML) describes what the simulator renders; the array file (see `array_config`)
describes the hardware. Wireless microphones are linked to the array file by name: the scenario gives
where each fiducial stands in the world, the array file gives the microphone's offset in the marker
frame. All positions are in the array file's world frame (REP 105 ``odom``), metres; yaw in radians
about +z; durations in seconds.

A scenario may describe a robot team (``team``: a start pose and a tour per robot, in one room with the
same source and wireless microphones): `Scenario.for_robot` gives robot k's own scenario, which one
simulator plays.

Also here: the ROS-free robot kinematics (a unicycle integrating ``cmd_vel``-style commands) and the
scripted tour controller that drives it from stop to stop and dwells at each.
"""

from dataclasses import dataclass, field, replace
import math
from typing import List, Optional, Sequence, Tuple

import numpy as np
import yaml

from dynarray_ros.core.package_files import config_file

__all__ = [
    'ScenarioError', 'RoomSpec', 'SourceSpec', 'NoiseSpec', 'SimCameraSpec', 'WirelessMicrophonePose',
    'TourStop', 'RobotSpec', 'TeamRobot', 'Scenario', 'parse_scenario', 'load_scenario',
    'default_scenario_file',
    'marker_rotation_facing', 'yaw_to_quaternion', 'RobotKinematics', 'TourController', 'wrap_angle',
    'SimulatedWorld',
]


class ScenarioError(ValueError):
    """A scenario file or dictionary is malformed; the message names the offending key."""


@dataclass
class RoomSpec:
    """
    A shoebox room: ``dimensions`` (3,) m, ``origin`` (3,) world position of its minimum corner, m.

    ``floor_reflection``: pressure reflection coefficient of the floor in [0, 1] (None = the walls').
    """

    dimensions: np.ndarray
    origin: np.ndarray
    rt60_s: float = 0.3
    max_images: int = 1500
    floor_reflection: Optional[float] = None

    def to_room(self, points_world):
        """Convert world points (n, 3) m to room coordinates (n, 3) m (minimum corner at 0)."""
        return np.asarray(points_world, dtype=float) - self.origin

    def contains(self, points_world, margin=0.0):
        """Return a boolean (n,) mask of the world points (n, 3) m at least ``margin`` m inside the room."""
        p = self.to_room(np.atleast_2d(points_world))
        return np.all((p >= margin) & (p <= self.dimensions - margin), axis=1)


@dataclass
class SourceSpec:
    """The sound source: world ``position`` (3,) m, signal ``kind``, level in dB SPL at 1 m."""

    position: np.ndarray
    kind: str = 'noise'
    level_db: float = 65.0


@dataclass
class NoiseSpec:
    """
    Noise levels in dB SPL: diffuse ambient, robot ego noise (at a base-frame point), sensor noise.

    ``full_scale_db`` is the sound pressure level (dB SPL) that reaches digital full scale (+-1.0) at an
    RMS of 1; ``diffuse_directions`` sets how many plane waves form the ambient field.
    """

    ambient_db: float = 35.0
    ego_db: Optional[float] = None
    ego_position: np.ndarray = field(default_factory=lambda: np.array([-0.2, 0.0, 0.4]))
    sensor_db: Optional[float] = None
    diffuse_directions: int = 32
    full_scale_db: float = 94.0


#: what the simulated camera can publish: grey, colour, or its raw Bayer mosaic (``bayer_<pattern>8``)
CAMERA_ENCODINGS = ('mono8', 'bgr8', 'rgb8', 'bayer_rggb8', 'bayer_bggr8', 'bayer_gbrg8', 'bayer_grbg8')


def bayer_pattern_of(encoding):
    """Return the Bayer pattern ('rggb', ...) of a ``bayer_*8`` encoding, None for any other."""
    if encoding.startswith('bayer_') and encoding.endswith('8'):
        return encoding[len('bayer_'):-1]
    return None


@dataclass
class SimCameraSpec:
    """The simulated camera: pinhole intrinsics (pixels), image rate (Hz of simulated time), noise."""

    width: int = 640
    height: int = 480
    fx: float = 520.0
    fy: float = 520.0
    cx: float = 319.5
    cy: float = 239.5
    rate_hz: float = 3.0
    pixel_noise: float = 2.0
    encoding: str = 'mono8'

    def matrix(self):
        """Return the camera matrix K (3, 3) in pixels."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


@dataclass
class WirelessMicrophonePose:
    """
    Where a wireless microphone's fiducial stands.

    ``marker_position`` (3,) m and ``marker_rotation`` (3, 3) map marker-frame points into the world
    (marker frame: origin at the square's centre, x right, y up, z out of the printed face);
    ``offset`` (3,) m is the microphone in the marker frame (from the array file).
    """

    name: str
    channel: int
    fiducial_id: int
    marker_position: np.ndarray
    marker_rotation: np.ndarray
    offset: np.ndarray
    marker_size: float

    @property
    def position(self):
        """World position of the microphone, (3,) m."""
        return self.marker_position + self.marker_rotation @ self.offset


@dataclass
class TourStop:
    """One tour location: base position (x, y) m in the world, final yaw rad, dwell time s."""

    position: np.ndarray
    yaw: float
    dwell_s: float


@dataclass
class RobotSpec:
    """Robot start pose and speed limits (m/s, rad/s)."""

    start_position: np.ndarray = field(default_factory=lambda: np.zeros(2))
    start_yaw: float = 0.0
    max_linear_speed: float = 0.5
    max_angular_speed: float = 1.2


@dataclass
class TeamRobot:
    """One robot of a team scenario: start position (x, y) m, start yaw rad and its own tour."""

    start_position: np.ndarray
    start_yaw: float
    tour: List[TourStop]


@dataclass
class Scenario:
    """A whole simulated scene (see the module docstring); ``team`` is empty for a single robot."""

    room: RoomSpec
    source: SourceSpec
    noise: NoiseSpec
    camera: SimCameraSpec
    robot: RobotSpec
    wireless: List[WirelessMicrophonePose]
    tour: List[TourStop]
    seed: int = 0
    team: List[TeamRobot] = field(default_factory=list)

    @property
    def team_size(self):
        """Number of robots the scenario describes (1 without a ``team`` section)."""
        return max(1, len(self.team))

    def for_robot(self, index):
        """
        Return robot ``index``'s scenario (0-based).

        It has the robot's own start pose and tour and shares the room, source and wireless microphones.
        A scenario without ``team`` is its own robot 0.
        """
        if not 0 <= index < self.team_size:
            raise ScenarioError(f'robot index {index}: the scenario has {self.team_size} robot(s)')
        if not self.team:
            return self
        member = self.team[index]
        robot = replace(self.robot, start_position=member.start_position, start_yaw=member.start_yaw)
        return replace(self, robot=robot, tour=list(member.tour))

    def wireless_positions(self):
        """Return {name: world position (3,) m} of the wireless microphones."""
        return {w.name: w.position for w in self.wireless}

    def tour_positions(self):
        """Return the tour's base positions (n_stops, 2) m (start pose first)."""
        pts = [self.robot.start_position] + [s.position for s in self.tour]
        return np.array(pts, dtype=float)


# team robot k's noise seeds are the scenario seed's plus k times this: far apart from the scenario seeds
# people write, and from seed + 1 (the image noise)
NOISE_SEED_STRIDE = 100003


def default_scenario_file():
    """Return the shipped ``config/scenario_default.yaml`` (installed copy first)."""
    return str(config_file('scenario_default.yaml'))


def _vector(value, key, n):
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise ScenarioError(f'{key}: expected {n} numbers, got {value!r}') from exc
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise ScenarioError(f'{key}: expected {n} finite numbers, got {value!r}')
    return arr


def _number(value, key, minimum=None, strict=False):
    try:
        x = float(value)
    except (TypeError, ValueError) as exc:
        raise ScenarioError(f'{key}: expected a number, got {value!r}') from exc
    if not math.isfinite(x):
        raise ScenarioError(f'{key}: expected a finite number, got {value!r}')
    if minimum is not None and (x < minimum or (strict and x == minimum)):
        raise ScenarioError(f'{key}: must be {">" if strict else ">="} {minimum}, got {x}')
    return x


def _optional_number(d, k, key, minimum=None):
    v = d.get(k)
    return None if v is None else _number(v, key, minimum)


def _section(d, k, key, required=True):
    v = d.get(k)
    if v is None:
        if required:
            raise ScenarioError(f'{key}: missing')
        return {}
    if not isinstance(v, dict):
        raise ScenarioError(f'{key}: expected a mapping, got {type(v).__name__}')
    return v


def wrap_angle(a):
    """Wrap angles (rad) to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def yaw_to_quaternion(yaw):
    """Return the quaternion (x, y, z, w) of a rotation by ``yaw`` rad about +z."""
    return np.array([0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)])


def _quaternion_matrix(q):
    x, y, z, w = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def marker_rotation_facing(marker_position, target):
    """
    Return the rotation (3, 3) world<-marker of an upright marker facing ``target`` (3,) m.

    The marker stays vertical (its y axis is world +z); its z axis points horizontally towards the target.
    """
    d = np.asarray(target, dtype=float) - np.asarray(marker_position, dtype=float)
    d[2] = 0.0
    n = np.linalg.norm(d)
    if n < 1e-9:
        raise ScenarioError('face_towards: the target is straight above or below the marker')
    z = d / n
    y = np.array([0.0, 0.0, 1.0])
    x = np.cross(y, z)
    return np.column_stack([x, y, z])


def _mic_entries(array_config):
    if array_config is None:
        return {}
    return {m.name: m for m in array_config.microphones}


def _parse_room(data):
    room_d = _section(data, 'room', 'room')
    dims = _vector(room_d.get('dimensions'), 'room.dimensions', 3)
    if np.any(dims <= 0):
        raise ScenarioError(f'room.dimensions: must be positive, got {dims.tolist()}')
    room = RoomSpec(dims, _vector(room_d.get('origin', [0.0, 0.0, 0.0]), 'room.origin', 3),
                    _number(room_d.get('rt60', 0.3), 'room.rt60', 0.0, strict=True),
                    int(_number(room_d.get('max_images', 1500), 'room.max_images', 1)),
                    _optional_number(room_d, 'floor_reflection', 'room.floor_reflection', 0.0))
    if room.floor_reflection is not None and room.floor_reflection > 1.0:
        raise ScenarioError(f'room.floor_reflection: must be <= 1, got {room.floor_reflection}')
    return room


def _parse_source(data, room):
    src_d = _section(data, 'source', 'source')
    source = SourceSpec(_vector(src_d.get('position'), 'source.position', 3),
                        str(src_d.get('signal', 'noise')),
                        _number(src_d.get('level_db', 65.0), 'source.level_db'))
    if not room.contains(source.position)[0]:
        raise ScenarioError(f'source.position: {source.position.tolist()} is outside the room')
    return source


def _parse_noise(data):
    noise_d = _section(data, 'noise', 'noise', required=False)
    return NoiseSpec(_number(noise_d.get('ambient_db', 35.0), 'noise.ambient_db'),
                     _optional_number(noise_d, 'ego_db', 'noise.ego_db'),
                     _vector(noise_d.get('ego_position', [-0.2, 0.0, 0.4]), 'noise.ego_position', 3),
                     _optional_number(noise_d, 'sensor_db', 'noise.sensor_db'),
                     int(_number(noise_d.get('diffuse_directions', 32), 'noise.diffuse_directions', 1)),
                     _number(noise_d.get('full_scale_db', 94.0), 'noise.full_scale_db'))


def _parse_camera(data):
    cam_d = _section(data, 'camera', 'camera', required=False)
    cam = SimCameraSpec()
    # (keys, minimum, strict): sizes are whole pixels >= 1, focal lengths and rate positive
    for keys, minimum, strict, kind in ((('width', 'height'), 1, False, int),
                                        (('fx', 'fy', 'rate_hz'), 0.0, True, float),
                                        (('cx', 'cy', 'pixel_noise'), 0.0, False, float)):
        for k in keys:
            if k in cam_d:
                setattr(cam, k, kind(_number(cam_d[k], f'camera.{k}', minimum, strict)))
    if 'cx' not in cam_d:
        cam.cx = (cam.width - 1) / 2.0
    if 'cy' not in cam_d:
        cam.cy = (cam.height - 1) / 2.0
    cam.encoding = str(cam_d.get('encoding', cam.encoding))
    if cam.encoding not in CAMERA_ENCODINGS:
        raise ScenarioError(f'camera.encoding: {cam.encoding!r} is not one of {", ".join(CAMERA_ENCODINGS)}')
    return cam


def _parse_robot(data):
    robot_d = _section(data, 'robot', 'robot', required=False)
    start_d = _section(robot_d, 'start', 'robot.start', required=False)
    return RobotSpec(_vector(start_d.get('position', [0.0, 0.0]), 'robot.start.position', 2),
                     _number(start_d.get('yaw', 0.0), 'robot.start.yaw'),
                     _number(robot_d.get('max_linear_speed', 0.5), 'robot.max_linear_speed', 0.0, True),
                     _number(robot_d.get('max_angular_speed', 1.2), 'robot.max_angular_speed', 0.0, True))


def _marker_rotation(w, key, pos):
    """World <- marker rotation (3, 3) of a wireless microphone entry: its orientation or face_towards."""
    if 'orientation' in w:
        q = _vector(w['orientation'], f'{key}.orientation', 4)
        if np.linalg.norm(q) < 1e-9:
            raise ScenarioError(f'{key}.orientation: zero quaternion')
        return _quaternion_matrix(q)
    if 'face_towards' in w:
        return marker_rotation_facing(pos, _vector(w['face_towards'], f'{key}.face_towards', 3))
    raise ScenarioError(f'{key}: give orientation [x, y, z, w] or face_towards [x, y, z]')


def _parse_wireless_entry(w, key, array_config, room):
    """One ``wireless_microphones`` entry (``key`` names it) as a `WirelessMicrophonePose`."""
    if not isinstance(w, dict) or 'name' not in w:
        raise ScenarioError(f'{key}: expected a mapping with a name')
    name = str(w['name'])
    entry = _mic_entries(array_config).get(name)
    if array_config is not None and (entry is None or entry.mount != 'fiducial'):
        raise ScenarioError(f'{key}.name: {name!r} is not a fiducial-mounted microphone of the array file')
    default_size = None if array_config is None else float(array_config.fiducials.size)
    pos = _vector(w.get('marker_position'), f'{key}.marker_position', 3)
    rot = _marker_rotation(w, key, pos)
    channel = w.get('channel', entry.channel if entry is not None else None)
    fid = w.get('fiducial_id', entry.fiducial_id if entry is not None else None)
    offset = w.get('offset', entry.offset if entry is not None else [0.0, 0.0, 0.0])
    size = w.get('marker_size', (entry.size if entry is not None and entry.size else default_size))
    if channel is None or fid is None or size is None:
        raise ScenarioError(f'{key}: channel, fiducial_id and marker_size are needed without an array file')
    wp = WirelessMicrophonePose(name, int(channel), int(fid), pos, rot, _vector(offset, f'{key}.offset', 3),
                                _number(size, f'{key}.marker_size', 0.0, True))
    if not room.contains(wp.position)[0]:
        raise ScenarioError(f'{key}.marker_position: the microphone {wp.position.tolist()} is outside the '
                            'room')
    return wp


def _parse_tour_stop(s, key, room):
    """One ``tour`` entry (``key`` names it) as a `TourStop`."""
    if not isinstance(s, dict):
        raise ScenarioError(f'{key}: expected a mapping')
    p = _vector(s.get('position'), f'{key}.position', 2)
    if not room.contains(np.array([p[0], p[1], 0.0]), margin=0.0)[0]:
        raise ScenarioError(f'{key}.position: {p.tolist()} is outside the room')
    return TourStop(p, _number(s.get('yaw', 0.0), f'{key}.yaw'),
                    _number(s.get('dwell', 2.0), f'{key}.dwell', 0.0))


def _parse_team(data, room):
    """Return the ``team`` entries as `TeamRobot`s ([] when absent); speed limits are ``robot``'s."""
    team = []
    for i, entry in enumerate(_listed(data, 'team', 'a list of robots')):
        key = f'team[{i}]'
        if not isinstance(entry, dict):
            raise ScenarioError(f'{key}: expected a mapping with start and tour')
        start_d = _section(entry, 'start', f'{key}.start')
        start = _vector(start_d.get('position'), f'{key}.start.position', 2)
        if not room.contains(np.array([start[0], start[1], 0.0]))[0]:
            raise ScenarioError(f'{key}.start.position: {start.tolist()} is outside the room')
        tour = [_parse_tour_stop(s, f'{key}.tour[{j}]', room)
                for j, s in enumerate(_listed(entry, 'tour', 'a list of stops'))]
        team.append(TeamRobot(start, _number(start_d.get('yaw', 0.0), f'{key}.start.yaw'), tour))
    return team


def _listed(data, k, what):
    """Return the list under ``data[k]`` ([] when absent); anything else raises, expecting ``what``."""
    v = data.get(k, [])
    if not isinstance(v, list):
        raise ScenarioError(f'{k}: expected {what}')
    return v


def parse_scenario(data, array_config=None):
    """
    Build a `Scenario` from a parsed YAML mapping.

    Parameters
    ----------
    data : dict
        The scenario (see ``config/scenario_default.yaml`` for every key).
    array_config : ArrayConfig, optional
        The array description; it supplies each wireless microphone's channel, fiducial id, offset
        (marker frame, m) and the marker size. Without it the scenario must give them itself.

    Raises
    ------
    ScenarioError
        With a message naming the offending key.

    """
    if not isinstance(data, dict):
        raise ScenarioError(f'scenario: expected a mapping at the top level, got {type(data).__name__}')
    room = _parse_room(data)
    source = _parse_source(data, room)
    noise = _parse_noise(data)
    cam = _parse_camera(data)
    robot = _parse_robot(data)
    wireless = [_parse_wireless_entry(w, f'wireless_microphones[{i}]', array_config, room)
                for i, w in enumerate(_listed(data, 'wireless_microphones', 'a list'))]
    tour = [_parse_tour_stop(s, f'tour[{i}]', room)
            for i, s in enumerate(_listed(data, 'tour', 'a list of stops'))]
    seed = int(_number(data.get('seed', 0), 'seed', 0))
    return Scenario(room, source, noise, cam, robot, wireless, tour, seed, _parse_team(data, room))


def load_scenario(path, array_config=None):
    """Read and parse a scenario YAML file (see `parse_scenario`); errors name the file and key."""
    try:
        with open(path, 'r', encoding='utf-8') as f:
            data = yaml.safe_load(f)
    except OSError as exc:
        raise ScenarioError(f'scenario file {path}: {exc.strerror}') from exc
    except yaml.YAMLError as exc:
        raise ScenarioError(f'scenario file {path}: not valid YAML: {exc}') from exc
    try:
        return parse_scenario(data, array_config)
    except ScenarioError as exc:
        raise ScenarioError(f'scenario file {path}: {exc}') from None


class RobotKinematics:
    """
    A planar unicycle (differential-drive) robot: pose (x, y) m and yaw rad in the world frame.

    `step` integrates a body-frame command (linear m/s along base x, angular rad/s about z) exactly
    along the arc it describes, after clipping it to the speed limits.
    """

    def __init__(self, x=0.0, y=0.0, yaw=0.0, max_linear_speed=0.5, max_angular_speed=1.2):
        self.x = float(x)
        self.y = float(y)
        self.yaw = float(wrap_angle(yaw))
        self.max_linear_speed = float(max_linear_speed)
        self.max_angular_speed = float(max_angular_speed)
        self.linear = 0.0
        self.angular = 0.0

    def step(self, dt, linear, angular):
        """Advance by ``dt`` s under the command (m/s, rad/s); non-finite commands count as zero."""
        if dt < 0:
            raise ValueError(f'dt must be >= 0, got {dt}')
        v = float(linear) if math.isfinite(linear) else 0.0
        w = float(angular) if math.isfinite(angular) else 0.0
        v = max(-self.max_linear_speed, min(self.max_linear_speed, v))
        w = max(-self.max_angular_speed, min(self.max_angular_speed, w))
        if abs(w) < 1e-9:
            self.x += v * dt * math.cos(self.yaw)
            self.y += v * dt * math.sin(self.yaw)
        else:
            new_yaw = self.yaw + w * dt
            r = v / w
            self.x += r * (math.sin(new_yaw) - math.sin(self.yaw))
            self.y -= r * (math.cos(new_yaw) - math.cos(self.yaw))
            self.yaw = float(wrap_angle(new_yaw))
        self.linear, self.angular = v, w

    def rotation(self):
        """Return the rotation world<-base (3, 3)."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    def translation(self):
        """Return the translation world<-base (3,) m (the base frame lies on the floor, z = 0)."""
        return np.array([self.x, self.y, 0.0])

    def quaternion(self):
        """Return the world<-base orientation, unit (x, y, z, w) of shape (4,)."""
        return yaw_to_quaternion(self.yaw)

    def to_world(self, points_base):
        """Map base-frame points (n, 3) m to world points (n, 3) m."""
        return np.atleast_2d(points_base) @ self.rotation().T + self.translation()


class TourController:
    """
    Drive a `RobotKinematics` through tour stops: turn towards, drive to, turn to the stop's yaw, dwell.

    A stop behind the robot is reached backing up (as a differential-drive robot would).

    Call `command(t, robot)` with the simulated time t (s) before every integration step; it returns the
    (linear m/s, angular rad/s) command and advances its state. ``dwelling`` is true while the robot
    stands still at a stop; ``done`` once the last dwell is over.
    """

    def __init__(self, stops: Sequence[TourStop], position_tolerance=0.03, yaw_tolerance=0.02,
                 heading_gain=4.0, distance_gain=1.5, min_speed=0.1):
        self.stops = list(stops)
        self.position_tolerance = float(position_tolerance)
        self.yaw_tolerance = float(yaw_tolerance)
        self.heading_gain = float(heading_gain)
        self.distance_gain = float(distance_gain)
        self.min_speed = float(min_speed)
        self.index = 0
        self.phase = 'drive' if self.stops else 'done'
        self.dwell_until = None
        self.arrivals: List[Tuple[int, float]] = []

    @property
    def done(self):
        """True once every stop has been visited and dwelt at."""
        return self.phase == 'done'

    @property
    def dwelling(self):
        """True while the robot stands at a stop."""
        return self.phase == 'dwell'

    def command(self, t, robot: RobotKinematics):
        """Return the (linear m/s, angular rad/s) command at simulated time ``t`` s for the robot's pose."""
        while True:
            if self.phase == 'done':
                return 0.0, 0.0
            stop = self.stops[self.index]
            dx, dy = stop.position[0] - robot.x, stop.position[1] - robot.y
            dist = math.hypot(dx, dy)
            if self.phase == 'drive':
                if dist <= self.position_tolerance:
                    self.phase = 'align'
                    continue
                heading_err = float(wrap_angle(math.atan2(dy, dx) - robot.yaw))
                direction = 1.0
                if abs(heading_err) > math.pi / 2:  # the goal is behind: back up instead of turning round
                    heading_err = float(wrap_angle(heading_err + math.pi))
                    direction = -1.0
                w = self.heading_gain * heading_err
                # turn on the spot first when far off heading, so the path stays near the straight line
                speed = min(max(self.distance_gain * dist, self.min_speed), robot.max_linear_speed)
                v = 0.0 if abs(heading_err) > 0.3 else speed * math.cos(heading_err)
                v *= direction
                return v, w
            if self.phase == 'align':
                err = float(wrap_angle(stop.yaw - robot.yaw))
                if abs(err) <= self.yaw_tolerance:
                    self.phase = 'dwell'
                    self.dwell_until = t + stop.dwell_s
                    self.arrivals.append((self.index, t))
                    continue
                w = self.heading_gain * err
                if abs(w) < 0.2:
                    w = math.copysign(0.2, err)
                return 0.0, w
            if self.phase == 'dwell':
                if t + 1e-9 >= self.dwell_until:
                    self.index += 1
                    self.phase = 'drive' if self.index < len(self.stops) else 'done'
                    continue
                return 0.0, 0.0


class SimulatedWorld:
    """
    A scenario being played: the robot moving through the room, and what its sensors deliver.

    Time ``t`` (s) starts at 0. `advance` moves the robot (scripted tour, overridden by velocity
    commands while they are fresh); `render_audio` gives the packet every microphone of the scenario
    records (robot microphones at the base pose passed in, wireless ones where the scenario puts them),
    continuous across packets; `render_image` the robot camera's view of the wireless microphones'
    fiducials. Everything is in the array file's world frame except inside the acoustic model, which works
    in room coordinates (``room.origin`` at 0).

    Parameters
    ----------
    scenario : Scenario
    array_config : ArrayConfig
    run_tour : bool
        Drive through ``scenario.tour``; False leaves the robot to velocity commands only.
    render_options : camera_renderer.RenderOptions, optional
        Camera rendering settings (default: clutter background, 4 samples per pixel, sensor noise from
        ``scenario.camera.pixel_noise``).
    robot_index : int
        Which robot of a team this world is (0-based): the room, source signal and camera background are
        the scenario's for every robot; robot k > 0 draws its own ambient, ego and sensor noise and image
        noise (robot 0 those of a single-robot scenario).

    """

    def __init__(self, scenario, array_config, run_tour=True, render_options=None, robot_index=0):
        # the heavy core modules are only needed once a scene is actually played
        from dynarray_ros.simulation.acoustic_simulator import AcousticScene
        from dynarray_ros.simulation.room_acoustics import ShoeboxRoom
        from dynarray_ros.simulation.source_signals import source_signal
        from dynarray_ros.simulation.camera_renderer import RenderOptions
        from dynarray_ros.vision.camera_model import CameraModel

        self.scenario = scenario
        self.config = array_config
        sc = scenario
        r = sc.robot
        self.robot = RobotKinematics(r.start_position[0], r.start_position[1], r.start_yaw,
                                     r.max_linear_speed, r.max_angular_speed)
        self.tour = TourController(sc.tour if run_tour else [])
        self.t = 0.0
        self._command = None  # (linear, angular, valid until t)
        self.n_commands = 0
        fs = float(array_config.sample_rate)
        c = float(array_config.speed_of_sound)
        room = ShoeboxRoom(sc.room.dimensions, sc.room.rt60_s, max_images=sc.room.max_images,
                           speed_of_sound=c, seed=sc.seed, floor_reflection=sc.room.floor_reflection)
        rng = np.random.default_rng(sc.seed)
        signal = source_signal(sc.source.kind, 20.0, fs, rng)
        ref = sc.source.level_db  # the acoustic model's levels are relative to the source 1 m away

        def rel(db):
            return None if db is None else float(db) - ref

        self.scene = AcousticScene(room, sc.room.to_room(sc.source.position), fs, signal,
                                   ambient_noise_db=rel(sc.noise.ambient_db),
                                   ego_noise_db=rel(sc.noise.ego_db),
                                   sensor_noise_db=rel(sc.noise.sensor_db), speed_of_sound=c,
                                   n_diffuse_directions=sc.noise.diffuse_directions,
                                   seed=sc.seed + NOISE_SEED_STRIDE * int(robot_index))
        # digital gain: source level at 1 m relative to full scale, over the signal's RMS
        self.gain = 10.0 ** ((ref - sc.noise.full_scale_db) / 20.0) / math.sqrt(self.scene.signal_power)
        placed = {w.name: w for w in sc.wireless}
        self.microphones = []  # (name, 'robot' | 'fiducial', base position or wireless pose), channel order
        for m in sorted(array_config.microphones, key=lambda m: m.channel):
            if m.mount == 'robot':
                self.microphones.append((m.name, 'robot', np.asarray(m.position, dtype=float)))
            elif m.name in placed:
                self.microphones.append((m.name, 'fiducial', placed[m.name]))
        self.channel_names = [m[0] for m in self.microphones]
        cam = sc.camera
        self.camera = CameraModel(cam.width, cam.height, cam.matrix(), np.zeros(5), 'plumb_bob',
                                  frame_id=array_config.camera.frame)
        self.render_options = render_options or RenderOptions(
            samples_per_pixel=4, read_noise=cam.pixel_noise / 255.0, background_seed=sc.seed,
            bayer_pattern=bayer_pattern_of(cam.encoding))
        self._image_rng = np.random.default_rng(sc.seed + 1 + NOISE_SEED_STRIDE * int(robot_index))
        # an unchanged view (robot standing, markers fixed) re-uses its noise-free render and only draws
        # new sensor noise (about a tenth of a full render); False renders every frame in full
        self.reuse_static_render = True
        self._last_image_key = None
        self._clean_render = None

    # ------------------------------------------------------------------ motion
    def command_velocity(self, linear, angular, hold_s=0.5):
        """Drive with (linear m/s, angular rad/s) for the next ``hold_s`` s, overriding the tour."""
        self._command = (float(linear), float(angular), self.t + float(hold_s))
        self.n_commands += 1

    @property
    def under_command(self):
        """True while a velocity command holds."""
        return self._command is not None and self.t < self._command[2]

    def advance(self, dt, max_step=0.01):
        """Advance the world by ``dt`` s, integrating the robot in steps of at most ``max_step`` s."""
        end = self.t + float(dt)
        while self.t < end - 1e-12:
            h = min(max_step, end - self.t)
            if self.under_command:
                v, w = self._command[:2]
            else:
                v, w = self.tour.command(self.t, self.robot)
            self.robot.step(h, v, w)
            self.t += h
        self.t = end

    def base_transform(self):
        """Return the world<-base pose now, a `geometry.Transform`."""
        from dynarray_ros.core.geometry import Transform
        return Transform(self.robot.rotation(), self.robot.translation())

    def microphone_positions(self, base_transform=None):
        """World positions (n_mics, 3) m of the recorded microphones in `channel_names` order."""
        T = base_transform or self.base_transform()
        out = []
        for _, mount, where in self.microphones:
            out.append(T.apply(where) if mount == 'robot' else where.position)
        return np.array(out, dtype=float).reshape(-1, 3)

    def source_position(self):
        """World position (3,) m of the sound source."""
        return np.asarray(self.scenario.source.position, dtype=float)

    # ------------------------------------------------------------------ sensors
    def render_audio(self, start_s, n_samples, base_transform=None):
        """
        Render the samples of every recorded microphone, (n_mics, n_samples) float32 at full scale +-1.

        ``start_s`` is the simulated time (s) of the first sample; the robot microphones and the ego-noise
        source stand where ``base_transform`` (world<-base, default: now) puts them for the whole packet.
        """
        T = base_transform or self.base_transform()
        mics = self.scenario.room.to_room(self.microphone_positions(T))
        ego = None
        if self.scenario.noise.ego_db is not None:
            ego = self.scenario.room.to_room(T.apply(self.scenario.noise.ego_position))
            if not self.scenario.room.contains(T.apply(self.scenario.noise.ego_position))[0]:
                ego = None
        frames = self.scene.render(mics, start_s, int(n_samples), ego_noise_position=ego)
        return (self.gain * frames).astype(np.float32)

    def camera_transform(self, base_transform=None):
        """Return the world<-camera (optical frame) pose, a `geometry.Transform`."""
        T = base_transform or self.base_transform()
        return T.compose(self.config.camera.transform)

    def render_image(self, base_transform=None):
        """Render the camera image now: a `camera_renderer.RenderResult` (``gray`` (h, w) uint8, truth)."""
        from dynarray_ros.core.geometry import Transform
        from dynarray_ros.simulation.camera_renderer import MarkerPlacement, render_scene
        T_cw = self.camera_transform(base_transform).inverse()
        markers = []
        for _, mount, w in self.microphones:
            if mount != 'fiducial':
                continue
            T_wm = Transform(w.marker_rotation, w.marker_position)
            markers.append(MarkerPlacement(w.fiducial_id, T_cw.compose(T_wm), w.marker_size))
        opts = self.render_options
        key = (np.round(T_cw.as_matrix(), 9).tobytes(), id(opts))
        if not (self.reuse_static_render and _noise_is_read_noise_only(opts)):
            return render_scene(self.camera, markers, self.config.fiducials.dictionary, opts, self._image_rng)
        if key != self._last_image_key:
            # the view changed: render it in full (scene and sensor noise)
            self._last_image_key, self._clean_render = key, None
            return render_scene(self.camera, markers, self.config.fiducials.dictionary, opts, self._image_rng)
        if self._clean_render is None:  # the second frame of an unchanged view: its noise-free render
            self._clean_render = render_scene(self.camera, markers, self.config.fiducials.dictionary,
                                              replace(opts, read_noise=0.0), self._image_rng)
        return _with_read_noise(self._clean_render, opts.read_noise, self._image_rng)


def _noise_is_read_noise_only(opts):
    """Tell whether the renderer's sensor stage is only Gaussian read noise on a linear, non-Bayer image."""
    return opts.full_well_electrons is None and opts.bayer_pattern is None and opts.gamma == 1.0


def _with_read_noise(clean, read_noise, rng):
    """
    Draw a new frame of an unchanged view: its noise-free render plus fresh read noise.

    The renderer adds N(0, read_noise) to the linear signal s and rounds 255 (s + n); here s is the
    noise-free frame's 8-bit value, so a pixel's mean can be off by the rounding of 255 s (at most 0.5 grey
    level; 0.002 levels on average over the default scenario's view, measured with the same noise draws)
    while the noise is the same (test/test_simulation_scenario_static_view.py).
    """
    import cv2
    from dynarray_ros.simulation.camera_renderer import RenderResult
    bgr = clean.image_bgr
    if read_noise > 0:
        out = bgr.astype(np.float32) * np.float32(1.0 / 255.0)
        out += rng.standard_normal(out.shape, dtype=np.float32) * np.float32(read_noise)
        bgr = np.clip(np.rint(np.clip(out, 0.0, 1.0) * 255.0), 0, 255).astype(np.uint8)
    return RenderResult(image_bgr=bgr, gray=cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY), bayer=None,
                        true_corners=clean.true_corners, visible_ids=list(clean.visible_ids),
                        visible_fraction=dict(clean.visible_fraction))
