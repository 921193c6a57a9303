# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Recent world positions of the wireless microphones, as a fusion node receives them, looked up by time.

A packet is localized with, per wireless microphone, the latest sighting at or before the packet stamp,
if it was seen recently enough; a "lost" entry (the tracker gave the microphone up) hides the sightings
before it. Sightings may arrive out of stamp order; each microphone keeps its most recent ``history``.
"""

from collections import deque
from dataclasses import dataclass
import threading
from typing import Dict, List, Optional, Tuple

import numpy as np

from dynarray_ros.core.microphone import KnownMicrophone

#: what a received entry says: a position, the microphone lost, every microphone forgotten, or unreadable
LOCATED, LOST, CLEAR, BAD = 'located', 'lost', 'clear', 'bad'


@dataclass(frozen=True)
class Sighting:
    """
    One entry of a microphone's history: ``stamp`` s; ``position`` (3,) m and ``sigma`` m, or lost.

    ``covariance`` (3, 3) m^2: the full position covariance when the sender gave one (None: ``sigma^2 I``).
    """

    stamp: float
    position: Optional[np.ndarray]
    sigma: float = 0.0
    channel: int = -1
    covariance: Optional[np.ndarray] = None

    @property
    def lost(self) -> bool:
        """True for the entry that marks the microphone lost from ``stamp`` on."""
        return self.position is None


class WirelessMicrophoneStore:
    """
    Sightings per wireless microphone, kept in stamp order; thread-safe.

    Parameters
    ----------
    history : int
        Entries kept per microphone (the oldest are forgotten).
    channel_of : dict, optional
        The array file's microphones, name -> channel (for :meth:`take`).
    world_frame : str
        The frame positions must be in (for :meth:`take`; '' accepts any).
    robot : iterable of str
        Robot-mounted microphones: their positions come from the robot pose, never from an entry
        (:meth:`take` refuses entries naming one).

    """

    def __init__(self, history: int = 64, channel_of: Optional[Dict[str, int]] = None, world_frame: str = '',
                 robot=()):
        self.channel_of = dict(channel_of or {})
        self.robot = frozenset(robot)
        self.world_frame = world_frame
        self._obs: Dict[str, deque] = {}
        self._history = int(history)
        self._lock = threading.Lock()

    def _insert(self, name: str, entry: Sighting):
        obs = self._obs.setdefault(name, deque(maxlen=self._history))
        if obs and entry.stamp < obs[-1].stamp:  # out of order: keep the history sorted by stamp
            items = sorted(list(obs) + [entry], key=lambda e: e.stamp)
            obs.clear()
            obs.extend(items[-self._history:])
        else:
            obs.append(entry)

    def add(self, name: str, channel: int, stamp: float, position, sigma: float, covariance=None):
        """Record one sighting (stamp s, position (3,) m, isotropic 1-sigma m, optional (3, 3) m^2)."""
        cov = None if covariance is None else np.asarray(covariance, dtype=float).reshape(3, 3)
        with self._lock:
            self._insert(name, Sighting(float(stamp), np.asarray(position, dtype=float), float(sigma),
                                        int(channel), cov))

    def remove(self, name: str, stamp: float):
        """Mark a microphone lost from ``stamp`` (s) on (ignored for a microphone never seen)."""
        with self._lock:
            if name in self._obs:
                self._insert(name, Sighting(float(stamp), None))

    def clear(self):
        """Forget every microphone."""
        with self._lock:
            self._obs.clear()

    def names(self) -> List[str]:
        """Names whose latest entry is a position (not lost), sorted."""
        with self._lock:
            return sorted(n for n, obs in self._obs.items() if obs and not obs[-1].lost)

    def at(self, stamp: float, timeout: float) -> Dict[str, KnownMicrophone]:
        """
        Return the microphones known at ``stamp`` (s): name -> KnownMicrophone.

        Per microphone, the latest entry at or before ``stamp``; it counts if it is a position seen at most
        ``timeout`` s before ``stamp``.
        """
        out = {}
        with self._lock:
            for name, obs in self._obs.items():
                for e in reversed(obs):
                    if e.stamp <= stamp:
                        if not e.lost and stamp - e.stamp <= timeout:
                            out[name] = KnownMicrophone(name, e.channel, e.position, e.sigma, e.covariance)
                        break
        return out

    def take(self, kind: str, text: str, channel: int, stamp: float, frame_id: str = '', position=None,
             sigma: float = 0.0, covariance=None) -> Tuple[str, Optional[str]]:
        """
        Take one received entry, checked against the array file's microphones and the world frame.

        ``kind`` is LOCATED, LOST, CLEAR or BAD; ``text`` the name ('' for the microphone of
        ``channel``); ``stamp`` s; ``position`` (3,) m, ``sigma`` m and optionally ``covariance`` (3, 3) m^2
        for LOCATED.

        Returns ``(key, message)``: a counter ``key`` and None when taken, or a warning ``key`` and the
        ``message`` saying why the entry is ignored ('', None: nothing to report). Refused: an entry naming
        a robot-mounted microphone, and one with id 0 and no text (what an unset marker carries).
        """
        if kind == CLEAR:
            self.clear()
            return '', None
        if not text and channel == 0:
            return 'unnamed microphone markers', ('microphone marker with id 0 and empty text (an unset '
                                                  'marker): names no microphone; refused')
        name = text or next((n for n, c in self.channel_of.items() if c == channel), None)
        if name in self.robot:
            return 'robot microphone markers', (f'microphone marker id {channel} text {text!r} names the '
                                                f'robot-mounted microphone {name}, placed by the robot pose: '
                                                'refused')
        if kind == LOST:
            if not name:
                return '', None
            self.remove(name, stamp)
            return 'microphones lost', None
        if name not in self.channel_of:
            return 'unknown microphones', (f'microphone marker id {channel} text {text!r}: not a microphone '
                                           'of the array file; ignored')
        if frame_id and self.world_frame and frame_id != self.world_frame:
            return 'microphones in wrong frame', (f'microphone {name}: frame {frame_id!r} is not the world '
                                                  f'frame {self.world_frame!r}; ignored')
        if kind == BAD:
            return 'bad microphone markers', f'microphone {name}: non-finite position or scale; ignored'
        self.add(name, self.channel_of[name], stamp, position, sigma, covariance)
        return 'microphone observations', None
