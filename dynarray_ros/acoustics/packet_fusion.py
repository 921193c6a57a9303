# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
One audio packet through the fusion: microphone positions at its stamp -> `SourceLocalizer` -> output.

`PacketFusion` gathers the microphones known at a packet's stamp (the robot ones from the robot pose
interpolated there, the wireless ones from the latest sighting within ``mic_timeout``,
`acoustics.wireless_microphones`), has the `acoustics.geometry_monitor.GeometryMonitor` judge them, runs
the localizer's core (likelihood and evidence update) and counts the outcome and its wall times (queue
wait, processing, extraction) in a ``core.diagnostics.Diagnostics``. Sources are extracted by wall time
(`acoustics.extraction_schedule`, ``extraction.period``): after a used packet when the period is over, or
later through `PacketFusion.extract_pending` (the trailing extraction of the newest packet's evidence).
A `FusionOutput` says what a node publishes: the clusters when an extraction ran (the best one as *the*
source when its combined log-likelihood ``L_c`` reaches ``min_log_likelihood``), and a copy of the
evidence log-odds at most once per ``evidence_period`` seconds of packet stamps and of wall time (a
replay faster than real time gets its clouds at that wall period: each is a copy of the grid, and rviz
draws no more; counted again from the first packet used after a reset). Stamps in s; the localizer is
guarded by `PacketFusion.lock`, which the node shares with whatever else reads or resets the evidence
(its autosave).
"""

from dataclasses import dataclass
import math
import re
import threading
import time
from typing import Any, Callable, List, Optional

import numpy as np

from dynarray_ros.acoustics.extraction_schedule import ExtractionSchedule
from dynarray_ros.acoustics.geometry_monitor import GeometryMonitor
from dynarray_ros.acoustics.source_localization import SourceLocalizer
from dynarray_ros.acoustics.wireless_microphones import WirelessMicrophoneStore
from dynarray_ros.core.geometry import PoseBuffer
from dynarray_ros.core.microphone import robot_and_wireless

#: sightings kept per wireless microphone for the packets still queued: 34 s of stamps at 30 images/s (at
#: least the odometry buffer's 30 s), 341 s at 3/s; 64 (21 s at 3/s) is less than a lagging node falls
#: behind (measured in bench/soak.py on a loaded machine)
WIRELESS_HISTORY = 1024


def reason_kind(reason: str) -> str:
    """Return the kind of a not-used reason: its text before the details ('(', ':' or ';')."""
    return re.split(r'[(:;]', reason, maxsplit=1)[0].strip()


@dataclass(frozen=True)
class FusionOutput:
    """
    What one used packet, or one trailing extraction, gives a node to publish.

    Attributes
    ----------
    clusters : list of SourceCluster or None
        The ranked clusters of the evidence, best first, when an extraction ran (None: none ran).
    evidence : numpy.ndarray or None
        A copy of the evidence log-odds, (n_cells,) in grid order, when an evidence cloud is due, else None.
    packet : acoustics.packet_queue.QueuedPacket or None
        The newest used packet the output covers (its stamp goes on the messages).

    """

    clusters: Optional[List]
    evidence: Optional[np.ndarray] = None
    packet: Any = None

    @property
    def extracted(self) -> bool:
        """Whether the output carries an extraction's clusters."""
        return self.clusters is not None

    def source(self, min_log_likelihood: float):
        """Return the best cluster when its ``log_likelihood`` reaches ``min_log_likelihood``, else None."""
        if self.clusters and self.clusters[0].log_likelihood >= min_log_likelihood:
            return self.clusters[0]
        return None


class PacketFusion:
    """
    Runs queued packets through a `SourceLocalizer` with the microphones of their stamp (module docstring).

    Parameters
    ----------
    localizer : SourceLocalizer
        The core pipeline (its evidence grid spans packets).
    config : core.array_config.ArrayConfig
        Its robot microphones, the channels of all microphones, the world frame and the grid.
    poses : core.geometry.PoseBuffer
        The robot poses (world<-base) by stamp.
    poses_lock : threading.Condition or Lock
        Held while reading ``poses`` (the node's lock around its inputs).
    diag : core.diagnostics.Diagnostics
        Where the outcome of each packet is counted.
    log : callable(level, text)
        The node's log for a new geometry verdict.
    warn : callable(key, message)
        The node's warning for a wireless sighting the store ignores.
    history : int
        Sightings kept per wireless microphone.
    period : float or None
        Wall seconds between two extractions (None: the localizer's ``extraction.period``; 0: every packet).
    clock : callable
        Wall clock, s (monotonic): the queue wait, processing time and evidence throttle read it.

    """

    def __init__(self, localizer: SourceLocalizer, config, poses: PoseBuffer, poses_lock, diag,
                 log: Callable[[str, str], None], warn: Callable[[str, str], None],
                 history: int = WIRELESS_HISTORY, period: Optional[float] = None,
                 clock: Callable[[], float] = time.monotonic):
        self.localizer = localizer
        self.poses = poses
        self.poses_lock = poses_lock
        self.robot = [(m.name, m.channel, m.position) for m in config.microphones if m.mount == 'robot']
        channels = {m.name: m.channel for m in config.microphones}
        self.wireless = WirelessMicrophoneStore(history, channels, config.world_frame,
                                                robot=(name for name, _, _ in self.robot))
        self.geometry = GeometryMonitor(config.grid, localizer.min_separation)
        self.diag = diag
        self.log = log
        self.warn = warn
        self.lock = threading.Lock()  # held around the localizer: no reset or save during a packet
        self.clock = clock
        self._last_evidence = (-math.inf, -math.inf)   # (packet stamp, wall time) of the last copy, s
        self.schedule = ExtractionSchedule(localizer.extraction.period if period is None else period)
        self._newest = None  # the newest used packet (its stamp goes on a trailing extraction's outputs)

    @property
    def needs_odometry(self) -> bool:
        """Tell whether the array has robot microphones (whose positions need the robot pose)."""
        return bool(self.robot)

    def sighting(self, kind: str, text: str, channel: int, stamp: float, frame_id: str, *located):
        """
        Record one wireless microphone entry in the store (arguments of `WirelessMicrophoneStore.take`).

        ``located``: its position (3,) m and sigma m when ``kind`` is LOCATED. An ignored entry is warned
        about, a taken one counted.
        """
        key, problem = self.wireless.take(kind, text, channel, stamp, frame_id, *located)
        if problem:
            self.warn(key, problem)
        elif key:
            self.diag.count(key)

    def known(self, stamp: float, pose, robot_sigma: float, mic_timeout: float) -> dict:
        """Microphones known at ``stamp`` s: robot ones at ``pose`` (None: unknown), wireless ones seen."""
        if pose is None and self.robot:
            self.diag.count('packets without odometry')
        return robot_and_wireless(self.robot, pose, robot_sigma,
                                  self.wireless.at(stamp, mic_timeout).values())

    def process(self, packet, robot_sigma: float, mic_timeout: float,
                evidence_period: float) -> Optional[FusionOutput]:
        """
        Localize one ``acoustics.packet_queue.QueuedPacket`` with the microphones known at its stamp.

        ``robot_sigma`` m: the robot microphones' position uncertainty; ``mic_timeout`` s: how old a
        wireless sighting may be; ``evidence_period`` s of stamps and of wall time between two evidence
        copies. Returns None when the packet was not used (counted with its reason); the output's
        clusters are None when no extraction was due after it.
        """
        start = self.clock()
        self.diag.latency('queue wait', start - packet.arrival)
        with self.poses_lock:
            pose = self.poses.at(packet.stamp)
        known = self.known(packet.stamp, pose, robot_sigma, mic_timeout)
        log = self.geometry.update(packet.names, known, self.diag)
        if log is not None:
            self.log(*log)
        with self.lock:
            result = self.localizer.process_packet(packet.frames, packet.names, packet.stamp, known,
                                                   extract=False)
            evidence = None
            last_stamp, last_wall = self._last_evidence
            if (result.used and packet.stamp - last_stamp >= evidence_period
                    and start - last_wall >= evidence_period):
                evidence, self._last_evidence = self.localizer.evidence.log_odds.copy(), (packet.stamp, start)
            if result.used:
                self._newest = packet
                self.schedule.packet_used()
        done = self.clock()
        self.diag.latency('processing', done - start)
        self.diag.tick('processed packets', done)
        if not result.used:
            self._count_not_used(result.reason)
            return None
        self.diag.count('packets used')
        self.diag.set_value('microphones in use', ', '.join(result.mic_ids))
        return FusionOutput(self._extract_if_due(done), evidence, packet)

    def extract_pending(self, now: float) -> Optional[FusionOutput]:
        """Run the trailing extraction when one is due at wall ``now``: its output, else None."""
        clusters = self._extract_if_due(now)
        return None if clusters is None else FusionOutput(clusters, None, self._newest)

    def _extract_if_due(self, now: float) -> Optional[List]:
        """Extract the sources when the schedule says so (counted, timed); the clusters or None."""
        with self.lock:
            if not self.schedule.due(now):
                return None
            start = self.clock()
            self.schedule.extracted(start)
            clusters = list(self.localizer.sources())
        self.diag.latency('extraction', self.clock() - start)
        self.diag.count('extractions')
        return clusters

    def _count_not_used(self, reason: str):
        self.diag.count('packets not used')
        # one counter per kind of reason (the details, e.g. which microphones, vary per packet)
        self.diag.count('not used: ' + reason_kind(reason))
        self.diag.set_value('last reason not used', reason)

    def source_published(self, best):
        """Count a published source and show it (``best``: its SourceCluster)."""
        self.diag.count('sources published')
        self.diag.set_value('best source', '[%.2f, %.2f, %.2f] L_c=%.1f' % (*best.centroid,
                                                                            best.log_likelihood))

    def sample_diagnostics(self):
        """Set the sampled values: wireless microphones, channel latencies, evidence updates, ego-noise."""
        self.diag.set_value('wireless microphones seen', ', '.join(self.wireless.names()) or 'none')
        latencies = sorted(self.localizer.likelihood.latencies.items())
        self.diag.set_value('channel latencies', ', '.join(f'{n} {d * 1e3:.3f} ms' for n, d in latencies)
                            or 'none')
        self.diag.set_value('evidence updates', int(self.localizer.evidence.n_updates))
        notch = self.localizer.likelihood.ego_notch
        if notch is not None:
            self.diag.set_value('ego-noise', notch.report())

    def reset(self):
        """Clear the evidence grid (counted as 'resets'); the next packet used gets an evidence copy again."""
        with self.lock:
            self.localizer.reset()
            self._last_evidence = (-math.inf, -math.inf)
            self.schedule.reset()
        self.diag.count('resets')
