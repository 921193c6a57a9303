# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The evaluation scenes rendered by an independent image-source simulator, pyroomacoustics.

``PraRoom`` stands in for ``simulation.room_acoustics.ShoeboxRoom`` inside ``AcousticScene`` (the same
methods: ``speed_of_sound``, ``contains``, ``impulse_response``, ``reference_impulse_response``), so a scene
rendered with it differs from ours only in the room's response to its point sources: the source signal,
the diffuse ambient, ego and sensor noise and the SNR calibration stay those of ``scenes``.

pyroomacoustics' conventions, checked here rather than assumed (``test/evaluation/test_pra_rooms.py``):

- every response it builds is delayed by ``frac_delay_length // 2`` samples (40 of its 81-tap
  fractional-delay filter), on top of the propagation delay: ``lead`` of the ``ImpulseResponse``;
- its image sources and arrival times are float32 (a few 1e-4 samples of rounding);
- a path of length ``r`` has the amplitude ``damping / r`` (no ``1 / (4 pi)``), as ours; a wall of energy
  absorption ``a`` scales a reflected path by ``sqrt(1 - a)``, as ours does; reflections keep their
  polarity;
- its responses are high-passed at 10 Hz by a zero-phase filter (ours: 40 Hz, causal): no delay either way;
- it has no late tail model: images up to ``max_order`` carry the whole reverberation.

Walls: ``absorption='ours'`` (default) gives pyroomacoustics the energy absorption of our room for the
scene's RT60 (the same physical room); ``'sabine'`` takes ``pyroomacoustics.inverse_sabine`` as a new user
would (a somewhat longer measured RT60, its image-source decay being slower than Sabine's formula).

Install: ``python -m pip install pyroomacoustics==0.10.1`` (also in requirements.txt's test section;
there is no rosdep key for it, so nothing under ``dynarray_ros/`` or ``test/`` imports it directly).
"""

import math

import numpy as np

from dynarray_ros.evaluation import scenes
from dynarray_ros.simulation.room_acoustics import ImpulseResponse

#: the pyroomacoustics release the cross-check was written against
PRA_VERSION = '0.10.1'
#: how the walls' absorption is chosen (module docstring)
ABSORPTION_MODES = ('ours', 'sabine')
#: cached responses per room (a scene needs 4 locations x 4 microphones, plus the SNR calibration)
_CACHE_SIZE = 256


def pra():
    """Return the pyroomacoustics module (ImportError with the install command when it is missing)."""
    try:
        import pyroomacoustics
    except ImportError as exc:   # pragma: no cover - depends on the environment
        raise ImportError('pyroomacoustics is missing: python -m pip install pyroomacoustics==%s'
                          % PRA_VERSION) from exc
    return pyroomacoustics


class PraRoom:
    """
    A shoebox room simulated by pyroomacoustics' image-source model, as ``AcousticScene`` uses a room.

    Parameters
    ----------
    dimensions : array_like (3,)
        Room size, m (room coordinates: minimum corner at 0, z up, the floor at z = 0).
    energy_absorption : float
        Energy absorption coefficient of every wall, in [0, 1).
    max_order : int
        Highest reflection order of the images.
    speed_of_sound : float
        m/s (set on each pyroomacoustics room, not in its global constants).
    floor_reflection : float, str or None
        Pressure reflection coefficient of the floor (None: the walls'), as ``ShoeboxRoom``'s; or the name
        of a pyroomacoustics material (e.g. 'carpet_cotton': absorption rising with frequency, by octave
        band), which ours cannot model.
    mic_orientation : callable or None
        As ``ShoeboxRoom``'s: None for omnidirectional microphones, else ``mic -> unit vector`` the
        microphone at ``mic`` faces, rendered by pyroomacoustics' own ``directivities.Cardioid``.

    """

    def __init__(self, dimensions, energy_absorption, max_order, speed_of_sound=343.0, floor_reflection=None,
                 mic_orientation=None):
        self.dimensions = np.asarray(dimensions, float).reshape(3)
        self.absorption = float(energy_absorption)
        self.reflection = math.sqrt(1.0 - self.absorption)
        self.max_order = int(max_order)
        self.speed_of_sound = float(speed_of_sound)
        named = floor_reflection is None or isinstance(floor_reflection, str)
        self.floor_reflection = floor_reflection if named else float(floor_reflection)
        self.mic_orientation = mic_orientation
        self._cache = {}

    def _directivities(self, mics):
        """Return pyroomacoustics cardioids facing ``mic_orientation`` of each of ``mics`` (n, 3), or None."""
        if self.mic_orientation is None:
            return None
        from pyroomacoustics.directivities import Cardioid, DirectionVector
        out = []
        for m in mics:
            o = np.asarray(self.mic_orientation(m), float)
            o = o / np.linalg.norm(o)
            out.append(Cardioid(DirectionVector(math.atan2(o[1], o[0]), math.acos(np.clip(o[2], -1.0, 1.0)),
                                                degrees=False)))
        return out

    def contains(self, points, margin=0.0):
        """Tell whether points (n, 3) m lie inside the room, ``margin`` m from every wall: (n,) bool."""
        p = np.atleast_2d(np.asarray(points, float))
        return np.all((p >= margin) & (p <= self.dimensions - margin), axis=1)

    def _materials(self):
        lib = pra()
        wall = lib.Material(self.absorption)
        if self.floor_reflection is None:
            return wall
        mats = {name: wall for name in ('east', 'west', 'north', 'south', 'ceiling')}
        if isinstance(self.floor_reflection, str):
            mats['floor'] = lib.Material(self.floor_reflection)
        else:
            mats['floor'] = lib.Material(1.0 - self.floor_reflection ** 2)
        return mats

    def room(self, source, mics, sample_rate, max_order=None):
        """Build a ``ShoeBox`` holding ``source`` (3,) m and ``mics`` (n, 3) m, its responses computed."""
        lib = pra()
        order = self.max_order if max_order is None else int(max_order)
        room = lib.ShoeBox(self.dimensions, fs=int(round(sample_rate)), materials=self._materials(),
                           max_order=order, air_absorption=False)
        room.set_sound_speed(self.speed_of_sound)
        room.add_source(np.asarray(source, float).reshape(3))
        mics = np.asarray(mics, float).reshape(-1, 3)
        room.add_microphone(mics.T, directivity=self._directivities(mics))
        room.compute_rir()
        return room

    def impulse_responses(self, source, mics, sample_rate):
        """Responses from ``source`` (3,) m to each of ``mics`` (n, 3) m: list of ``ImpulseResponse``."""
        mics = np.asarray(mics, float).reshape(-1, 3)
        keys = [self._key(source, m, sample_rate) for m in mics]
        missing = [i for i, k in enumerate(keys) if k not in self._cache]
        if missing:
            room = self.room(source, mics[missing], sample_rate)
            lead = pra().constants.get('frac_delay_length') // 2
            for j, i in enumerate(missing):
                if len(self._cache) >= _CACHE_SIZE:
                    self._cache.pop(next(iter(self._cache)))
                self._cache[keys[i]] = ImpulseResponse(np.asarray(room.rir[j][0], float), lead,
                                                       float(sample_rate))
        return [self._cache[k] for k in keys]

    def impulse_response(self, source, mic, sample_rate):
        """Response from ``source`` (3,) m to ``mic`` (3,) m (``ImpulseResponse``, cached)."""
        return self.impulse_responses(source, np.asarray(mic, float)[None], sample_rate)[0]

    reference_impulse_response = impulse_response

    @staticmethod
    def _key(source, mic, sample_rate):
        return (tuple(np.round(np.asarray(source, float), 9)), tuple(np.round(np.asarray(mic, float), 9)),
                float(sample_rate))

    def paths(self, source, mic, sample_rate, max_order=1):
        """
        Return the image paths up to ``max_order``: ``(delays s (k,), gains (k,), orders (k,))``.

        Gains are pressure amplitudes at ``mic`` relative to 1 m from the source (``damping / r``, the scale
        of its responses too, and of ours), sorted by delay.
        """
        room = self.room(source, np.asarray(mic, float)[None], sample_rate, max_order=max_order)
        src = room.sources[0]
        images = np.asarray(src.images, float).T
        dist = np.linalg.norm(images - np.asarray(mic, float), axis=1)
        gains = np.asarray(src.damping, float)[0] / dist
        order = np.argsort(dist, kind='stable')
        return dist[order] / self.speed_of_sound, gains[order], np.asarray(src.orders)[order]


def scene_pra_room(scene, absorption='ours', floor_reflection=None, mic_orientation=None):
    """
    Return the scene's room for pyroomacoustics (room coordinates, see ``scenes``).

    ``absorption``: 'ours' (our ``ShoeboxRoom``'s for the scene's RT60) or 'sabine' (pyroomacoustics'
    ``inverse_sabine``); the image order is ``inverse_sabine``'s, enough for 60 dB of decay either way.
    """
    if absorption not in ABSORPTION_MODES:
        raise ValueError('absorption must be one of %s, got %r' % (ABSORPTION_MODES, absorption))
    alpha_sabine, order = pra().inverse_sabine(scene.rt60_s, scene.room_dimensions, scene.speed_of_sound)
    alpha = scenes.scene_room(scene).absorption if absorption == 'ours' else alpha_sabine
    return PraRoom(scene.room_dimensions, alpha, order, scene.speed_of_sound, floor_reflection,
                   mic_orientation)


def record_pra_scene(scene, absorption='ours', floor_reflection=None):
    """Every packet of ``scene`` (as ``scenes.record_scene``), the room simulated by pyroomacoustics."""
    room = scene_pra_room(scene, absorption, floor_reflection)
    src = scene.to_room(scene.source_position)
    mics = np.vstack([scene.to_room(scene.mic_positions(k)) for k in range(scene.n_locations)])
    room.impulse_responses(src, mics, scene.sample_rate)     # one image-source run for all of them
    return scenes.record_scene(scene, scenes.build_acoustic_scene(scene, room=room))
