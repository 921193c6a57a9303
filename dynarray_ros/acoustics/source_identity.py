# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Persistent source identities: each extracted source keeps its id from one extraction to the next.

Every extraction's sources (positions and covariances, m and m^2) are associated with the sources of the
previous ones by an optimal one-to-one assignment (Hungarian, ``scipy.optimize.linear_sum_assignment``) on
the squared Mahalanobis distance ``d^2 = dx^T (C_new + C_old)^-1 dx``, gated at ``gate`` sigmas: a source
inside the gate of a known one takes its id (and its position and covariance replace the known ones); a
source no known one claims gets a new id, one more than the largest given so far (ids are never reused:
the first is 1). A known source that no new source claims keeps its id for ``keep`` further extractions
(a source that drops below the cluster threshold for a packet or two is the same source when it comes
back), then is forgotten. The rank order of the sources plays no part: two sources that swap rank keep
their ids. Not thread-safe: the node calls it from its worker thread.
"""

from dataclasses import dataclass
from typing import List

import numpy as np
from scipy.optimize import linear_sum_assignment

#: added to the summed covariance before inverting it, m^2: keeps it invertible for exact positions
COVARIANCE_JITTER_M2 = 1e-12
#: the largest id a UINT32 field can carry; ids wrap to 1 after it (not reached in practice)
MAX_ID = 2 ** 32 - 1


@dataclass
class _Known:
    """One known source: ``id``, last ``position`` (3,) m, ``covariance`` (3, 3) m^2, extractions missed."""

    id: int
    position: np.ndarray
    covariance: np.ndarray
    missed: int = 0


class SourceIdentities:
    """
    Ids of the sources across extractions (module docstring).

    Parameters
    ----------
    gate : float
        Mahalanobis gate, sigmas: a new source farther than this from a known one is another source.
    keep : int
        Extractions a known source is kept while unclaimed (0: forgotten at the first miss).

    """

    def __init__(self, gate: float = 3.0, keep: int = 10):
        if not gate > 0:
            raise ValueError(f'gate must be > 0 sigmas, got {gate}')
        if int(keep) < 0:
            raise ValueError(f'keep must be >= 0 extractions, got {keep}')
        self.gate = float(gate)
        self.keep = int(keep)
        self._known: List[_Known] = []
        self._last_id = 0

    @property
    def n_known(self) -> int:
        """Sources currently known (claimed in the last extraction or kept while unclaimed)."""
        return len(self._known)

    def reset(self):
        """Forget every known source (the next ids still count on: an id is never given twice)."""
        self._known = []

    def _distances(self, positions, covariances):
        """Squared Mahalanobis distances (n_known, n_new) of every known source to every new one."""
        d2 = np.empty((len(self._known), len(positions)))
        for i, k in enumerate(self._known):
            dx = positions - k.position
            s = covariances + k.covariance + np.eye(3) * COVARIANCE_JITTER_M2
            d2[i] = np.einsum('ni,ni->n', dx, np.linalg.solve(s, dx[:, :, None])[:, :, 0])
        return d2

    def assign(self, positions, covariances) -> List[int]:
        """
        Return the id of each source of one extraction, in the given order.

        ``positions`` (n, 3) m and ``covariances`` (n, 3, 3) m^2 in the world frame (n may be 0).
        """
        pos = np.asarray(positions, dtype=float).reshape(-1, 3)
        cov = np.asarray(covariances, dtype=float).reshape(-1, 3, 3)
        if len(cov) != len(pos):
            raise ValueError(f'{len(pos)} positions but {len(cov)} covariances')
        ids = [0] * len(pos)
        claimed = set()
        if self._known and len(pos):
            d2 = self._distances(pos, cov)
            rows, cols = linear_sum_assignment(np.where(d2 <= self.gate ** 2, d2, 1e300))
            for r, c in zip(rows, cols):
                if d2[r, c] <= self.gate ** 2:
                    k = self._known[r]
                    k.position, k.covariance, k.missed = pos[c].copy(), cov[c].copy(), 0
                    ids[c] = k.id
                    claimed.add(r)
        kept = [k for i, k in enumerate(self._known) if i in claimed or k.missed < self.keep]
        for i, k in enumerate(self._known):
            if i not in claimed and k.missed < self.keep:
                k.missed += 1
        for c in range(len(pos)):
            if not ids[c]:
                self._last_id = self._last_id % MAX_ID + 1
                ids[c] = self._last_id
                kept.append(_Known(ids[c], pos[c].copy(), cov[c].copy()))
        self._known = kept
        return ids
