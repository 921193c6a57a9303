# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
A microphone whose world position is known at a given time: the type every stage shares.

Also the two rules every path that builds these follows: :func:`isotropic_sigma` (one sigma for a
position covariance) and :func:`robot_and_wireless` (robot microphones from the pose plus the wireless
ones).
"""

from dataclasses import dataclass
import math
from typing import Dict, Iterable, Optional, Sequence, Tuple

import numpy as np

#: position uncertainty of a robot-mounted microphone, m: the mount's machining and calibration tolerance
ROBOT_MIC_SIGMA_M = 0.005


@dataclass(frozen=True, eq=False)
class KnownMicrophone:
    """
    A microphone whose position is known at a given time.

    Attributes
    ----------
    name : str
        Microphone (and packet channel) name.
    channel : int
        Channel index in the array configuration (informational; packets are matched by name).
    position : ndarray (3,)
        World-frame position in metres.
    sigma : float
        Isotropic 1-sigma position uncertainty in metres (0 for perfectly known).
    covariance : ndarray (3, 3) or None
        Full world-frame position covariance, m^2, when known (then ``sigma`` is its
        :func:`isotropic_sigma`); None: ``sigma^2 I``.

    """

    name: str
    channel: int
    position: np.ndarray
    sigma: float = 0.0
    covariance: Optional[np.ndarray] = None

    def __post_init__(self):
        p = np.asarray(self.position, dtype=float)
        if p.shape != (3,):
            raise ValueError(f'microphone {self.name!r}: position must have shape (3,), got {p.shape}')
        sigma = float(self.sigma)
        if math.isnan(sigma) or sigma < 0:
            raise ValueError(f'microphone {self.name!r}: sigma must be >= 0 m, got {self.sigma}')
        object.__setattr__(self, 'position', p)
        object.__setattr__(self, 'sigma', sigma)
        if self.covariance is not None:
            C = np.asarray(self.covariance, dtype=float)
            if C.shape != (3, 3) or not np.all(np.isfinite(C)):
                raise ValueError(f'microphone {self.name!r}: covariance must be a finite (3, 3) matrix '
                                 '(m^2)')
            object.__setattr__(self, 'covariance', C)

    @classmethod
    def from_covariance(cls, name: str, channel: int, position, covariance) -> 'KnownMicrophone':
        """Build one at ``position`` (3,) m with ``covariance`` (3, 3) m^2 and its :func:`isotropic_sigma`."""
        return cls(name, channel, position, isotropic_sigma(covariance), np.asarray(covariance, dtype=float))

    def position_covariance(self) -> np.ndarray:
        """Return the (3, 3) position covariance, m^2: ``covariance``, else ``sigma^2 I``."""
        return np.eye(3) * self.sigma ** 2 if self.covariance is None else self.covariance


def isotropic_sigma(covariance) -> float:
    """
    Return the one isotropic 1-sigma (m) that stands for a (3, 3) position covariance (m^2) everywhere.

    The square root of the largest eigenvalue: the uncertainty along the worst direction, so a pair weight
    from it never treats a microphone as better known than it is along any axis. The ``microphones`` topic
    (writer and reader) carries it; where the full covariance travels (the tracker's ``KnownMicrophone``,
    the ``microphone_table``) the pair weights use that instead (``spatial_likelihood.delay_variances``).
    """
    C = np.asarray(covariance, dtype=float)
    if C.shape != (3, 3):
        raise ValueError(f'covariance must have shape (3, 3), got {C.shape}')
    return float(math.sqrt(max(float(np.linalg.eigvalsh(C)[-1]), 0.0)))


def robot_and_wireless(robot: Sequence[Tuple[str, int, np.ndarray]], pose, robot_sigma: float,
                       wireless: Iterable[KnownMicrophone] = ()) -> Dict[str, KnownMicrophone]:
    """
    Return the microphones known at one time: the robot's, placed by the pose, plus the wireless ones.

    Parameters
    ----------
    robot : sequence of (name, channel, position (3,) m in the base frame)
        The robot-mounted microphones.
    pose : core.geometry.Transform or None
        World <- base at that time; None (no odometry): no robot microphone is known.
    robot_sigma : float
        Isotropic 1-sigma of every robot microphone, m.
    wireless : iterable of KnownMicrophone
        The wireless microphones known at that time (world frame); one of the same name as a robot
        microphone replaces it.

    Returns
    -------
    dict
        name -> KnownMicrophone, robot microphones first.

    """
    known = {}
    if pose is not None and len(robot):
        world = pose.apply(np.array([p for _, _, p in robot], dtype=float).reshape(-1, 3))
        for (name, channel, _), p in zip(robot, world):
            known[name] = KnownMicrophone(name, channel, p, robot_sigma)
    for m in wireless:
        known[m.name] = m
    return known
