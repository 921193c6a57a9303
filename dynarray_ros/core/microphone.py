# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""A microphone whose world position is known at a given time: the type every stage shares."""

from dataclasses import dataclass
import math

import numpy as np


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

    """

    name: str
    channel: int
    position: np.ndarray
    sigma: float = 0.0

    def __post_init__(self):
        p = np.asarray(self.position, dtype=float)
        if p.shape != (3,):
            raise ValueError(f'microphone {self.name!r}: position must have shape (3,), got {p.shape}')
        sigma = float(self.sigma)
        if math.isnan(sigma) or sigma < 0:
            raise ValueError(f'microphone {self.name!r}: sigma must be >= 0 m, got {self.sigma}')
        object.__setattr__(self, 'position', p)
        object.__setattr__(self, 'sigma', sigma)
