# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Per-microphone world-position tracks built from camera sightings.

Each wireless microphone has one track: a position estimate (3,) m and its covariance (3, 3) m^2 in the
world frame.  A new sighting ``z`` with covariance ``Rz`` is compared with the track by the Mahalanobis
distance ``d^2 = (z - x)^T (P + Rz)^-1 (z - x)``:

* ``d <= gate_sigma``: the microphone is where it was; the sighting is fused (information filter, so the
  covariance shrinks with repeated sightings).  Before each fusion a random-walk process noise
  ``process_noise^2 * dt`` (m^2) is added and the covariance is floored at ``min_sigma^2``, so the track can
  never become more certain than the camera calibration allows, and a slowly nudged microphone is followed.
* ``d > gate_sigma``: the sighting is rejected as an outlier, but remembered; when ``move_confirm``
  mutually consistent sightings in a row land elsewhere, the microphone has really moved and the track is
  restarted there.
* not seen for ``mic_timeout_s``: the track is lost (reported once, so a node can publish DELETE).

All times are message stamps in seconds; the tracker never reads a clock.  A stamp that goes back by more
than ``mic_timeout_s`` (a replayed recording restarted) resets the affected track.  The tunables are
:class:`TrackerSettings` (array-file section ``tuning.tracker``).
"""

from dataclasses import dataclass, field
import math
from typing import ClassVar, Dict, List, Optional

import numpy as np

from dynarray_ros.core.microphone import isotropic_sigma, KnownMicrophone
from dynarray_ros.core.tunables import check_settings, OPEN_MARGIN, tunable

# added to the innovation covariance, m^2: keeps it invertible for exact (zero-covariance) sightings
INNOVATION_JITTER_M2 = 1e-12
# added to a sighting's covariance before inverting it, m^2
SIGHTING_JITTER_M2 = 1e-15
# added to the floor of the track covariance's eigenvalues, m^2: positive definite with min_sigma 0
FLOOR_JITTER_M2 = 1e-18
# a covariance eigenvalue below minus this (m^2) is not rounding: not positive semi-definite
PSD_TOLERANCE_M2 = 1e-12


@dataclass
class MicrophoneTrack:
    """
    State of one microphone.

    Attributes
    ----------
    name : str
    channel : int
    position : ndarray, shape (3,)
        World position, m.
    covariance : ndarray, shape (3, 3)
        World position covariance, m^2.
    last_seen : float
        Stamp of the latest fused sighting, s.
    first_seen : float
        Stamp the track (re)started, s.
    n_fused : int
        Sightings fused since the track (re)started.
    pending : list
        Rejected sightings ``(stamp, position, covariance)`` that may confirm a move.

    """

    name: str
    channel: int
    position: np.ndarray
    covariance: np.ndarray
    last_seen: float
    first_seen: float
    n_fused: int = 1
    pending: List[tuple] = field(default_factory=list)

    @property
    def sigma(self):
        """Isotropic 1-sigma uncertainty, m: square root of the largest covariance eigenvalue."""
        return isotropic_sigma(self.covariance)


@dataclass
class TrackEvent:
    """Something a node reports: ``kind`` in {'new', 'moved', 'lost'}, microphone ``name``, ``stamp`` s."""

    kind: str
    name: str
    stamp: float


def _check_observation(name, stamp, position, covariance):
    z = np.asarray(position, dtype=float).reshape(-1)
    if z.shape != (3,) or not np.all(np.isfinite(z)):
        raise ValueError('microphone %r: position must be a finite (3,) vector of metres, got %r'
                         % (name, position))
    C = np.asarray(covariance, dtype=float)
    if C.shape != (3, 3) or not np.all(np.isfinite(C)):
        raise ValueError('microphone %r: covariance must be a finite (3, 3) matrix of m^2' % (name,))
    C = 0.5 * (C + C.T)
    if np.linalg.eigvalsh(C)[0] < -PSD_TOLERANCE_M2:
        raise ValueError('microphone %r: covariance is not positive semi-definite' % (name,))
    s = float(stamp)
    if not math.isfinite(s):
        raise ValueError('microphone %r: stamp must be a finite number of seconds, got %r' % (name, stamp))
    return s, z, C


@dataclass(frozen=True)
class TrackerSettings:
    """Gate, move confirmation, process noise, uncertainty floor and timeout of :class:`MicrophoneTracker`."""

    SECTION: ClassVar[str] = 'tracker'

    mic_timeout_s: float = tunable(2.0, 'A microphone not seen for this long is lost (and deleted)', 's',
                                   lo=0.01, hi=1e6)
    # a zero gate would fuse only a sighting exactly at the track's estimate: every other one is a move
    gate_sigma: float = tunable(4.0, 'Mahalanobis gate for accepting a sighting as the same place',
                                'sigmas', lo=OPEN_MARGIN, hi=100)
    move_confirm: int = tunable(3, 'Mutually consistent out-of-gate sightings in a row that confirm a '
                                'move (1 follows every jump)', lo=1, hi=100)
    process_noise: float = tunable(0.002, 'Random-walk position noise added before each fusion',
                                   'm/sqrt(s)', lo=0, hi=10)
    min_sigma: float = tunable(0.001, 'Floor of a track\'s 1-sigma uncertainty per axis', 'm', lo=0, hi=10)

    def __post_init__(self):
        """Check every field against its declaration (the fields have no relations to check)."""
        check_settings(self)


class MicrophoneTracker:
    """
    Outlier rejection, move acceptance, fusion and timeout of wireless-microphone positions.

    Parameters
    ----------
    settings : TrackerSettings, optional
        Gate, move confirmation, process noise, uncertainty floor, timeout (the defaults when omitted).
    channels : dict[str, int], optional
        Channel of each microphone name (can also be given per observation).

    """

    def __init__(self, settings=None, channels=None):
        self.settings = settings if settings is not None else TrackerSettings()
        if not isinstance(self.settings, TrackerSettings):
            raise TypeError('settings must be TrackerSettings, got %s' % type(self.settings).__name__)
        self.channels = dict(channels or {})
        self.tracks: Dict[str, MicrophoneTrack] = {}
        self._events: List[TrackEvent] = []
        self.counters = {'observations': 0, 'fused': 0, 'outliers': 0, 'moves': 0, 'losses': 0, 'new': 0,
                         'time_resets': 0}

    @property
    def mic_timeout_s(self) -> float:
        """A microphone not seen for this long is lost, s."""
        return float(self.settings.mic_timeout_s)

    # ------------------------------------------------------------------ updates
    def observe(self, name, stamp, position, covariance, channel=None):
        """
        Add one sighting.

        Parameters
        ----------
        name : str
            Microphone name.
        stamp : float
            Image stamp, s.
        position : array_like, shape (3,)
            World position, m.
        covariance : array_like, shape (3, 3)
            World covariance of the sighting, m^2.
        channel : int, optional
            Channel index (else from ``channels``; -1 if unknown).

        Returns
        -------
        str
            What happened: 'new', 'fused', 'outlier' or 'moved'.

        """
        stamp, z, R = _check_observation(name, stamp, position, covariance)
        if channel is not None:
            self.channels[name] = int(channel)
        self.counters['observations'] += 1
        self.expire(stamp)
        tr = self.tracks.get(name)
        if tr is not None and stamp < tr.last_seen - self.mic_timeout_s:
            self.counters['time_resets'] += 1
            tr = None
        if tr is None:
            self._start(name, stamp, z, R, 'new')
            return 'new'
        P = self._predicted(tr, stamp)
        S = P + R + np.eye(3) * INNOVATION_JITTER_M2
        d = z - tr.position
        d2 = float(d @ np.linalg.solve(S, d))
        if d2 <= self.settings.gate_sigma ** 2:
            Rj = R + np.eye(3) * SIGHTING_JITTER_M2
            info = np.linalg.inv(P) + np.linalg.inv(Rj)
            Pn = np.linalg.inv(info)
            xn = Pn @ (np.linalg.solve(P, tr.position) + np.linalg.solve(Rj, z))
            tr.position = xn
            tr.covariance = self._floor(Pn)
            tr.last_seen = max(tr.last_seen, stamp)
            tr.n_fused += 1
            tr.pending.clear()
            self.counters['fused'] += 1
            return 'fused'
        self.counters['outliers'] += 1
        # a move is confirmed by sightings consistent with each other (not with the old place)
        tr.pending = [p for p in tr.pending if stamp - p[0] <= self.mic_timeout_s]
        if tr.pending:
            pz, pC = self._combine(tr.pending)
            dd = z - pz
            if float(dd @ np.linalg.solve(pC + R, dd)) > self.settings.gate_sigma ** 2:
                tr.pending = []
        tr.pending.append((stamp, z, R))
        if len(tr.pending) >= self.settings.move_confirm:
            pz, pC = self._combine(tr.pending)
            n = len(tr.pending)
            self._start(name, stamp, pz, pC, 'moved')
            self.tracks[name].n_fused = n
            self.counters['moves'] += 1
            return 'moved'
        return 'outlier'

    def expire(self, stamp):
        """Lose tracks not seen for ``mic_timeout_s`` before ``stamp`` (s); returns their names."""
        lost = [n for n, t in self.tracks.items() if float(stamp) - t.last_seen > self.mic_timeout_s]
        for n in lost:
            del self.tracks[n]
            self.counters['losses'] += 1
            self._events.append(TrackEvent('lost', n, float(stamp)))
        return lost

    def pop_events(self):
        """Events ('new', 'moved', 'lost') since the last call, oldest first; each is reported once."""
        ev, self._events = self._events, []
        return ev

    def reset(self):
        """Forget every track (no events)."""
        self.tracks.clear()
        self._events.clear()

    # ------------------------------------------------------------------ queries
    def known(self, stamp):
        """
        Microphones whose position is known at ``stamp`` (s).

        Returns
        -------
        dict[str, core.microphone.KnownMicrophone]
            ``sigma`` is the track's largest 1-sigma (m), including process noise since the last sighting.
            Tracks older than ``mic_timeout_s`` are expired first (and reported by :meth:`pop_events`).

        """
        self.expire(stamp)
        out = {}
        for n, t in self.tracks.items():
            P = self._predicted(t, stamp)
            out[n] = KnownMicrophone.from_covariance(n, t.channel, t.position.copy(), P)
        return out

    def track(self, name) -> Optional[MicrophoneTrack]:
        """Return the current track of ``name`` or None."""
        return self.tracks.get(name)

    # ------------------------------------------------------------------ internals
    def _start(self, name, stamp, z, R, kind):
        self.tracks[name] = MicrophoneTrack(name=name, channel=int(self.channels.get(name, -1)),
                                            position=np.array(z, dtype=float), covariance=self._floor(R),
                                            last_seen=stamp, first_seen=stamp)
        if kind == 'new':
            self.counters['new'] += 1
        self._events.append(TrackEvent(kind, name, stamp))

    def _predicted(self, tr, stamp):
        dt = max(0.0, stamp - tr.last_seen)
        return tr.covariance + np.eye(3) * (self.settings.process_noise ** 2 * dt)

    def _floor(self, C):
        C = 0.5 * (np.asarray(C, dtype=float) + np.asarray(C, dtype=float).T)
        w, V = np.linalg.eigh(C)
        w = np.maximum(w, self.settings.min_sigma ** 2 + FLOOR_JITTER_M2)
        return (V * w) @ V.T

    @staticmethod
    def _combine(pending):
        info = np.zeros((3, 3))
        vec = np.zeros(3)
        for _, z, R in pending:
            Ri = np.linalg.inv(R + np.eye(3) * SIGHTING_JITTER_M2)
            info += Ri
            vec += Ri @ z
        C = np.linalg.inv(info)
        return C @ vec, C
