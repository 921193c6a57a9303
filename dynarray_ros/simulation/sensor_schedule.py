# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
When each simulated sensor fires, on the simulated timeline.

Odometry and ground truth start at t = 0, camera images half a period in; audio packets are
``packet_s`` long and packet ``n`` (its first sample at ``n packet_s``) is due once it is complete, at
``(n + 1) packet_s``. Half-way through each packet a *midpoint* event marks where the robot stands while
the packet is recorded (its microphones are rendered at that pose for the whole packet).
"""

from dataclasses import dataclass
from typing import List

ODOMETRY = 'odometry'
IMAGE = 'image'
PACKET_MIDPOINT = 'packet_midpoint'
AUDIO_PACKET = 'audio_packet'
GROUND_TRUTH = 'ground_truth'
# the order in which events due at the same time are handled (a midpoint before the packet it belongs to)
EVENT_ORDER = (ODOMETRY, IMAGE, PACKET_MIDPOINT, AUDIO_PACKET, GROUND_TRUTH)
# events this close to the current time (s) are due now: periods added up in floating point drift apart
SIMULTANEOUS_S = 1e-9


@dataclass(frozen=True)
class ScheduledEvent:
    """One due event: its ``kind`` (one of `EVENT_ORDER`) and ``index`` (0 for the first of its kind)."""

    kind: str
    index: int


class SensorSchedule:
    """
    The next time of every periodic sensor event (see the module docstring).

    Parameters
    ----------
    packet_s : float
        Audio packet duration, s.
    odometry_period_s, image_period_s, ground_truth_period_s : float
        Periods of those events, s (simulated time).

    """

    def __init__(self, packet_s: float, odometry_period_s: float, image_period_s: float,
                 ground_truth_period_s: float):
        self.packet_s = float(packet_s)
        self._period = {ODOMETRY: float(odometry_period_s), IMAGE: float(image_period_s),
                        PACKET_MIDPOINT: self.packet_s, GROUND_TRUTH: float(ground_truth_period_s)}
        self._next = {ODOMETRY: 0.0, IMAGE: 0.5 * self._period[IMAGE], PACKET_MIDPOINT: 0.5 * self.packet_s,
                      AUDIO_PACKET: self.packet_s, GROUND_TRUTH: 0.0}
        self._count = dict.fromkeys(EVENT_ORDER, 0)

    def next_time(self) -> float:
        """Return the simulated time (s) of the earliest pending event."""
        return min(self._next.values())

    def take_due(self, t: float) -> List[ScheduledEvent]:
        """Return the events due at ``t`` (s) in `EVENT_ORDER`; each is rescheduled one period later."""
        due = [kind for kind in EVENT_ORDER if self._next[kind] <= t + SIMULTANEOUS_S]
        events = []
        for kind in due:
            n = self._count[kind]
            events.append(ScheduledEvent(kind, n))
            self._count[kind] = n + 1
            if kind == AUDIO_PACKET:
                # from the packet count, not by adding up: the packet boundaries are exact sample times
                self._next[kind] = (n + 2) * self.packet_s
            else:
                self._next[kind] += self._period[kind]
        return events
