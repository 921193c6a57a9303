# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Sound levels of the simulated experiments: A-weighting and the noise calibration of an acoustic scene.

The source is set to 65 dBA at the microphones (``Levels.source_reference``), diffuse ventilation-like
ambient noise to 49 dBA at the microphones, robot ego-noise to 51 dBA at the robot microphones and
independent sensor noise 30 dB below the ambient. Levels are A-weighted (``a_weighted_level``) as the
paper's dBA figures are.
"""

from dataclasses import dataclass
from typing import Optional

import numpy as np

from dynarray_ros.simulation.acoustic_simulator import AcousticScene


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
