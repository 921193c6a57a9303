# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The array description file: sample format, frames, camera mount, fiducials, microphones and the grid.

Every node reads the same YAML file (parameter ``array_file``; default :func:`default_array_file`). The
file is checked completely at load time: anything malformed raises :class:`ArrayConfigError` whose message
starts with the key path, e.g. ``microphones[2].fiducial_id: missing for mount 'fiducial'``. Keys this
module does not know are allowed (the file may carry more) but warned about with
:class:`ArrayConfigWarning` and listed in :attr:`ArrayConfig.warnings`, so typos do not pass unnoticed.
"""

from dataclasses import dataclass, field
import math
from pathlib import Path
from typing import Dict, List, Optional
import warnings

import numpy as np
import yaml

from dynarray_ros.core.geometry import normalize_quaternion, Transform
from dynarray_ros.core.package_files import config_file
from dynarray_ros.core.spatial_grid import GridSpec
from dynarray_ros.core.tunables import settings_from_mapping, TunableError

MOUNTS = ('robot', 'fiducial')
#: packets longer than this are refused (same bound as the packet reader)
MAX_PACKET_SAMPLES = 1 << 20
#: plausible speed of sound in air, m/s
SPEED_OF_SOUND_RANGE = (200.0, 500.0)
#: largest accepted per-microphone latency, s: digital wireless receivers delay by a few ms; 0.1 s (34 m of
#: path) is far beyond any receiver and catches a value typed in ms instead of s
MAX_LATENCY_S = 0.1
# sections of the optional ``tuning`` mapping; each is read by the settings dataclass whose SECTION it is
TUNING_SECTIONS = ('likelihood', 'evidence', 'extraction', 'refinement', 'air', 'explaining_away', 'detector',
                   'marker_pose', 'tracker')
# the keys the loader knows in each mapping of the file, by key path ('' the top level, 'microphones[]' every
# microphone): other keys are warned about and ignored, other tuning sections refused;
# config/array.schema.json names the same keys
TOP_KEYS = ('sample_rate', 'packet_samples', 'speed_of_sound', 'frames', 'camera', 'fiducials', 'microphones',
            'grid', 'ego_noise', 'tuning')
FRAMES_KEYS = ('world', 'base')
CAMERA_KEYS = ('frame', 'position', 'orientation')
FIDUCIALS_KEYS = ('dictionary', 'size')
MICROPHONE_KEYS = ('name', 'channel', 'mount', 'position', 'fiducial_id', 'offset', 'size', 'latency')
GRID_KEYS = ('min', 'max', 'resolution')
KNOWN_KEYS = {'': TOP_KEYS, 'frames': FRAMES_KEYS, 'camera': CAMERA_KEYS, 'fiducials': FIDUCIALS_KEYS,
              'microphones[]': MICROPHONE_KEYS, 'grid': GRID_KEYS, 'tuning': TUNING_SECTIONS}


class ArrayConfigError(ValueError):
    """A malformed array description; the message starts with the offending key."""


class ArrayConfigWarning(UserWarning):
    """Something in the array description that is accepted but probably a mistake (e.g. unknown key)."""


@dataclass(frozen=True)
class CameraMount:
    """
    The robot camera: its optical ``frame`` name and pose in the base frame.

    Attributes
    ----------
    frame : str
        Optical frame id (z forward, x right, y down).
    position : ndarray, shape (3,)
        Camera origin in the base frame, m.
    orientation : ndarray, shape (4,)
        Unit quaternion (x, y, z, w) rotating optical-frame vectors into the base frame.

    """

    frame: str
    position: np.ndarray
    orientation: np.ndarray

    @property
    def transform(self) -> Transform:
        """``T_base_camera``: maps points in the optical frame into the base frame."""
        return Transform.from_pose(self.position, self.orientation)


@dataclass(frozen=True)
class FiducialConfig:
    """Fiducial markers: OpenCV predefined ``dictionary`` name and default black-square ``size``, m."""

    dictionary: str
    size: float


@dataclass(frozen=True)
class MicrophoneConfig:
    """
    One microphone of the array.

    Attributes
    ----------
    name : str
        Unique name; also the name of its field in audio packets.
    channel : int
        Unique input channel index (0-based) on the capture device.
    mount : str
        ``'robot'`` (fixed on the robot, ``position`` in the base frame) or ``'fiducial'`` (carries a
        marker, located by the camera).
    position : ndarray, shape (3,), or None
        Base-frame position, m (robot mount only).
    fiducial_id : int or None
        Marker id (fiducial mount only).
    offset : ndarray, shape (3,), or None
        Microphone position in the marker frame, m (fiducial mount only; default zeros).
    size : float or None
        Side of this microphone's marker, m, when it differs from ``fiducials.size``.
    latency : float
        Fixed delay of this channel behind the others, s (e.g. a digital wireless receiver's), in
        [0, ``MAX_LATENCY_S``]; removed from the channel before GCC-PHAT (default 0).

    """

    name: str
    channel: int
    mount: str
    position: Optional[np.ndarray] = None
    fiducial_id: Optional[int] = None
    offset: Optional[np.ndarray] = None
    size: Optional[float] = None
    latency: float = 0.0


@dataclass
class ArrayConfig:
    """The whole array description (see the module docstring); build it with :func:`load_array_config`."""

    sample_rate: float
    packet_samples: int
    speed_of_sound: float
    world_frame: str
    base_frame: str
    camera: CameraMount
    fiducials: FiducialConfig
    microphones: List[MicrophoneConfig]
    grid: GridSpec
    ego_noise: List[np.ndarray] = field(default_factory=list)
    tuning: Dict[str, dict] = field(default_factory=dict)
    warnings: List[str] = field(default_factory=list)
    source: str = ''

    def settings(self, cls):
        """
        Return the settings dataclass ``cls`` (``cls.SECTION`` names its section) with the file's ``tuning``.

        Raises :class:`ArrayConfigError` naming ``tuning.<section>.<key>`` for an unknown key or bad value.
        """
        section = cls.SECTION
        if section not in TUNING_SECTIONS:
            raise ValueError(f'{cls.__name__}.SECTION {section!r} is not one of {TUNING_SECTIONS}')
        try:
            return settings_from_mapping(cls, self.tuning.get(section), f'tuning.{section}')
        except TunableError as exc:
            where = f'{self.source}: ' if self.source else ''
            raise ArrayConfigError(f'{where}{exc}') from None

    @property
    def names(self) -> List[str]:
        """Microphone names in file order."""
        return [m.name for m in self.microphones]

    @property
    def n_channels(self) -> int:
        """Channels a capture device must deliver: highest channel index + 1."""
        return max(m.channel for m in self.microphones) + 1

    @property
    def packet_duration(self) -> float:
        """Duration of one packet, s."""
        return self.packet_samples / self.sample_rate

    def microphone(self, name: str) -> MicrophoneConfig:
        """Return the microphone called ``name`` (KeyError if none)."""
        for m in self.microphones:
            if m.name == name:
                return m
        raise KeyError(f'no microphone named {name!r} in the array file')

    @property
    def latencies(self) -> Dict[str, float]:
        """Latency in s of each microphone that has one (name -> s; microphones without are left out)."""
        return {m.name: m.latency for m in self.microphones if m.latency > 0}

    def by_channel(self) -> Dict[int, MicrophoneConfig]:
        """Microphones keyed by channel index."""
        return {m.channel: m for m in self.microphones}

    def by_fiducial_id(self) -> Dict[int, MicrophoneConfig]:
        """Fiducial-mounted microphones keyed by marker id."""
        return {m.fiducial_id: m for m in self.microphones if m.mount == 'fiducial'}

    def marker_size(self, mic: MicrophoneConfig) -> float:
        """Marker side of a fiducial microphone, m (its own ``size`` or the default)."""
        return mic.size if mic.size is not None else self.fiducials.size


def default_array_file() -> Path:
    """Return the shipped ``config/array.yaml`` (installed copy first, see `core.package_files`)."""
    return config_file('array.yaml')


def load_array_config(path=None) -> ArrayConfig:
    """
    Read and check an array description file.

    Parameters
    ----------
    path : str or Path, optional
        YAML file; default :func:`default_array_file`.

    Raises
    ------
    ArrayConfigError
        The file cannot be read, is not YAML, or any key is malformed (message names the key).

    """
    path = Path(path) if path not in (None, '') else default_array_file()
    try:
        text = path.read_text(encoding='utf-8')
    except (OSError, UnicodeDecodeError) as exc:
        raise ArrayConfigError(f'{path}: cannot read the array file: {exc}') from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ArrayConfigError(f'{path}: not valid YAML: {exc}') from None
    try:
        config = parse_array_config(doc)
    except ArrayConfigError as exc:
        raise ArrayConfigError(f'{path}: {exc}') from None
    config.source = str(path)
    return config


class _Parser:
    def __init__(self):
        self.warnings = []

    def mapping(self, value, key, known):
        if not isinstance(value, dict):
            raise ArrayConfigError(f'{key}: must be a mapping, got {_kind(value)}')
        for k in value:
            if k not in known:
                where = f'{key}.{k}' if key else str(k)
                self.warnings.append(f'{where}: unknown key (ignored)')
        return value

    @staticmethod
    def required(d, name, key):
        if name not in d or d[name] is None:
            raise ArrayConfigError(f'{key}: missing')
        return d[name]

    @staticmethod
    def number(value, key, positive=False):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ArrayConfigError(f'{key}: must be a number, got {_kind(value)}')
        value = float(value)
        if not math.isfinite(value):
            raise ArrayConfigError(f'{key}: must be finite, got {value}')
        if positive and value <= 0:
            raise ArrayConfigError(f'{key}: must be positive, got {value:g}')
        return value

    @staticmethod
    def integer(value, key, minimum=None):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ArrayConfigError(f'{key}: must be an integer, got {_kind(value)}')
        if minimum is not None and value < minimum:
            raise ArrayConfigError(f'{key}: must be >= {minimum}, got {value}')
        return value

    @staticmethod
    def string(value, key):
        if not isinstance(value, str) or not value.strip():
            raise ArrayConfigError(f'{key}: must be a non-empty string, got {_kind(value)}')
        if value != value.strip() or any(c.isspace() for c in value):
            raise ArrayConfigError(f'{key}: must not contain white space, got {value!r}')
        return value

    def vector(self, value, key, n):
        if not isinstance(value, (list, tuple)) or len(value) != n:
            raise ArrayConfigError(f'{key}: must be a list of {n} numbers, got {_kind(value)}')
        return np.array([self.number(v, f'{key}[{i}]') for i, v in enumerate(value)])


def _kind(value):
    if isinstance(value, (list, tuple)):
        return f'a list of {len(value)}'
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + '...'


def _check_dictionary(name, key):
    # validated against OpenCV when it is importable, so a typo fails at start-up, not at detection time
    try:
        import cv2
    except ImportError:
        return
    aruco = getattr(cv2, 'aruco', None)
    if aruco is not None and not isinstance(getattr(aruco, name, None), int):
        raise ArrayConfigError(f'{key}: {name!r} is not an OpenCV predefined dictionary (e.g. DICT_4X4_50)')


def parse_array_config(doc) -> ArrayConfig:
    """
    Check an array description already parsed from YAML (a dict) and build the :class:`ArrayConfig`.

    Quaternions within 1e-2 of unit norm are normalised, others refused. Duplicate microphone names,
    channels or fiducial ids are refused. Unknown keys are warned about (:class:`ArrayConfigWarning`).

    Raises
    ------
    ArrayConfigError
        Naming the first malformed key.

    """
    p = _Parser()
    top = p.mapping(doc, '', TOP_KEYS)
    sample_rate = p.number(p.required(top, 'sample_rate', 'sample_rate'), 'sample_rate', positive=True)
    packet_samples = p.integer(p.required(top, 'packet_samples', 'packet_samples'), 'packet_samples', 1)
    if packet_samples > MAX_PACKET_SAMPLES:
        raise ArrayConfigError(f'packet_samples: {packet_samples} exceeds the limit of {MAX_PACKET_SAMPLES}')
    c = p.number(p.required(top, 'speed_of_sound', 'speed_of_sound'), 'speed_of_sound', positive=True)
    if not SPEED_OF_SOUND_RANGE[0] <= c <= SPEED_OF_SOUND_RANGE[1]:
        raise ArrayConfigError(f'speed_of_sound: {c:g} m/s is outside the plausible range for air '
                               f'{SPEED_OF_SOUND_RANGE[0]:g}..{SPEED_OF_SOUND_RANGE[1]:g} m/s')

    frames = p.mapping(p.required(top, 'frames', 'frames'), 'frames', FRAMES_KEYS)
    world = p.string(p.required(frames, 'world', 'frames.world'), 'frames.world')
    base = p.string(p.required(frames, 'base', 'frames.base'), 'frames.base')
    if world == base:
        raise ArrayConfigError(f'frames.base: must differ from frames.world ({world!r})')

    camera = _parse_camera(p, p.required(top, 'camera', 'camera'))

    fid = p.mapping(p.required(top, 'fiducials', 'fiducials'), 'fiducials', FIDUCIALS_KEYS)
    dictionary = p.string(p.required(fid, 'dictionary', 'fiducials.dictionary'), 'fiducials.dictionary')
    _check_dictionary(dictionary, 'fiducials.dictionary')
    size = p.number(p.required(fid, 'size', 'fiducials.size'), 'fiducials.size', positive=True)

    mics_doc = p.required(top, 'microphones', 'microphones')
    if not isinstance(mics_doc, list) or not mics_doc:
        raise ArrayConfigError(f'microphones: must be a non-empty list, got {_kind(mics_doc)}')
    mics = [_parse_microphone(p, m, f'microphones[{i}]') for i, m in enumerate(mics_doc)]
    _check_unique(mics)
    if len(mics) < 2:
        p.warnings.append('microphones: fewer than two microphones, no time difference can be measured')

    grid_doc = p.mapping(p.required(top, 'grid', 'grid'), 'grid', GRID_KEYS)
    lo = p.vector(p.required(grid_doc, 'min', 'grid.min'), 'grid.min', 3)
    hi = p.vector(p.required(grid_doc, 'max', 'grid.max'), 'grid.max', 3)
    res = p.number(p.required(grid_doc, 'resolution', 'grid.resolution'), 'grid.resolution', positive=True)
    try:
        grid = GridSpec(lo, hi, res)
    except ValueError as exc:
        raise ArrayConfigError(f'grid: {exc}') from None

    ego_noise = _parse_ego_noise(p, top.get('ego_noise'))
    tuning = _parse_tuning(p, top.get('tuning'))
    for w in p.warnings:
        warnings.warn(f'array file: {w}', ArrayConfigWarning, stacklevel=2)
    return ArrayConfig(sample_rate=sample_rate, packet_samples=packet_samples, speed_of_sound=c,
                       world_frame=world, base_frame=base,
                       camera=camera,
                       fiducials=FiducialConfig(dictionary, size), microphones=mics, grid=grid,
                       ego_noise=ego_noise, tuning=tuning, warnings=list(p.warnings))


def _parse_camera(p, doc) -> CameraMount:
    cam = p.mapping(doc, 'camera', CAMERA_KEYS)
    cam_frame = p.string(p.required(cam, 'frame', 'camera.frame'), 'camera.frame')
    cam_pos = p.vector(p.required(cam, 'position', 'camera.position'), 'camera.position', 3)
    q = p.vector(p.required(cam, 'orientation', 'camera.orientation'), 'camera.orientation', 4)
    try:
        q = normalize_quaternion(q)
    except ValueError as exc:
        raise ArrayConfigError(f'camera.orientation: {exc}') from None
    return CameraMount(cam_frame, cam_pos, q)


def _check_unique(mics):
    # names, channels and marker ids each identify one microphone
    for attr in ('name', 'channel', 'fiducial_id'):
        seen = {}
        for i, m in enumerate(mics):
            value = getattr(m, attr)
            if value is None:
                continue
            if value in seen:
                raise ArrayConfigError(f'microphones[{i}].{attr}: {value!r} is already used by '
                                       f'microphones[{seen[value]}]')
            seen[value] = i


def _parse_ego_noise(p, doc) -> List[np.ndarray]:
    # base-frame positions of the robot's own noise sources (fan, motors); absent: none
    if doc is None:
        return []
    if not isinstance(doc, list):
        raise ArrayConfigError(f'ego_noise: must be a list of base-frame positions [x, y, z], '
                               f'got {_kind(doc)}')
    return [p.vector(v, f'ego_noise[{i}]', 3) for i, v in enumerate(doc)]


def _parse_tuning(p, doc) -> Dict[str, dict]:
    # only the shape is checked here; each section's keys and values are checked by its settings class
    # (ArrayConfig.settings), which the stage using them calls when it is built
    if doc is None:
        return {}
    if not isinstance(doc, dict):
        raise ArrayConfigError(f'tuning: must be a mapping of sections, got {_kind(doc)}')
    out = {}
    for section, values in doc.items():
        if section not in TUNING_SECTIONS:
            raise ArrayConfigError(f'tuning.{section}: unknown section (known: {", ".join(TUNING_SECTIONS)})')
        if not isinstance(values, dict):
            raise ArrayConfigError(f'tuning.{section}: must be a mapping of settings, got {_kind(values)}')
        out[section] = dict(values)
    return out


def _parse_microphone(p, doc, key) -> MicrophoneConfig:
    d = p.mapping(doc, key, MICROPHONE_KEYS)
    name = p.string(p.required(d, 'name', f'{key}.name'), f'{key}.name')
    channel = p.integer(p.required(d, 'channel', f'{key}.channel'), f'{key}.channel', 0)
    latency = _parse_latency(p, d.get('latency'), f'{key}.latency')
    mount = p.required(d, 'mount', f'{key}.mount')
    if mount not in MOUNTS:
        raise ArrayConfigError(f'{key}.mount: must be one of {", ".join(MOUNTS)}, got {_kind(mount)}')
    if mount == 'robot':
        for other in ('fiducial_id', 'offset', 'size'):
            if d.get(other) is not None:
                raise ArrayConfigError(f"{key}.{other}: only for mount 'fiducial', this one is 'robot'")
        if d.get('position') is None:
            raise ArrayConfigError(f"{key}.position: missing for mount 'robot'")
        return MicrophoneConfig(name, channel, mount,
                                position=p.vector(d['position'], f'{key}.position', 3), latency=latency)
    if d.get('position') is not None:
        raise ArrayConfigError(f"{key}.position: only for mount 'robot' (a fiducial microphone is placed "
                               f"by its marker; use offset)")
    if d.get('fiducial_id') is None:
        raise ArrayConfigError(f"{key}.fiducial_id: missing for mount 'fiducial'")
    fiducial_id = p.integer(d['fiducial_id'], f'{key}.fiducial_id', 0)
    offset = np.zeros(3) if d.get('offset') is None else p.vector(d['offset'], f'{key}.offset', 3)
    size = None if d.get('size') is None else p.number(d['size'], f'{key}.size', positive=True)
    return MicrophoneConfig(name, channel, mount, fiducial_id=fiducial_id, offset=offset, size=size,
                            latency=latency)


def _parse_latency(p, value, key) -> float:
    if value is None:
        return 0.0
    latency = p.number(value, key)
    if not 0.0 <= latency <= MAX_LATENCY_S:
        raise ArrayConfigError(f'{key}: must lie in [0, {MAX_LATENCY_S:g}] s, got {latency:g} '
                               f'(seconds, not milliseconds)')
    return latency
