# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Playing a `SimulatedWorld` forward event by event and collecting what its sensors deliver.

:class:`SensorPlayback` follows a :class:`~dynarray_ros.simulation.sensor_schedule.SensorSchedule`: each
:meth:`~SensorPlayback.step` advances the world to the next event time and returns the outputs due then
(:class:`OdometrySample`, :class:`AudioPacket`, :class:`CameraFrame`, :class:`GroundTruth`), in the
schedule's order. Times are simulated seconds from t = 0; a caller that stamps messages adds its own
epoch. It also knows when the run is over: ``end_delay_s`` after the scripted tour, or at
``max_duration_s``.
"""

from dataclasses import dataclass
import threading
from typing import Optional

import numpy as np

from dynarray_ros.simulation.sensor_schedule import (AUDIO_PACKET, GROUND_TRUTH, IMAGE, ODOMETRY,
                                                     PACKET_MIDPOINT, SensorSchedule)


@dataclass(frozen=True)
class OdometrySample:
    """The robot's world<-base ``pose`` (a `Transform`) and body velocity (m/s, rad/s) at ``t`` (s)."""

    t: float
    pose: object
    linear: float
    angular: float


@dataclass(frozen=True)
class AudioPacket:
    """One packet: ``frames`` (n_channels, n_samples) float32, first sample at ``start_s`` (s)."""

    start_s: float
    frames: np.ndarray


@dataclass(frozen=True)
class CameraFrame:
    """
    One camera image at ``t`` (s) as a camera driver would send it.

    ``pixels``: (h, w) uint8 for mono8 and bayer_*8 (the raw mosaic), (h, w, 3) uint8 BGR otherwise;
    ``visible_ids``: fiducial ids in view.
    """

    t: float
    pixels: np.ndarray
    visible_ids: list


@dataclass(frozen=True)
class GroundTruth:
    """The true source position (3,) m and the scenario's wireless microphone poses, at ``t`` (s)."""

    t: float
    source: np.ndarray
    wireless: list


@dataclass(frozen=True)
class PlaybackStep:
    """One event time ``t`` (s): the ``outputs`` due then, and whether the tour was completed at it."""

    t: float
    outputs: list
    tour_completed: bool


class SensorPlayback:
    """
    Steps a world through its sensor schedule (see the module docstring).

    Parameters
    ----------
    world : SimulatedWorld
        The scene being played (its ``scenario`` has the wireless microphones and the tour).
    schedule : SensorSchedule
        When each sensor fires.
    packet_samples : int
        Samples per audio packet.
    encoding : str
        Camera encoding: mono8, bayer_*8 or a colour encoding.
    run_tour : bool
        Whether the world drives the scenario's tour (else no tour is ever completed).
    end_delay_s : float
        Simulated time between the end of the tour and the end of the run, s.
    max_duration_s : float
        End of the run, s; 0: no limit.
    lock : threading.Lock, optional
        Held while the world moves (velocity commands may arrive from another thread).

    """

    def __init__(self, world, schedule: SensorSchedule, packet_samples: int, encoding: str, run_tour: bool,
                 end_delay_s: float = 0.0, max_duration_s: float = 0.0,
                 lock: Optional[threading.Lock] = None):
        self.world = world
        self.schedule = schedule
        self.packet_samples = int(packet_samples)
        self.encoding = encoding
        self.run_tour = bool(run_tour)
        self.end_delay_s = float(end_delay_s)
        self.max_duration_s = float(max_duration_s)
        self.lock = lock or threading.Lock()
        self.tour_done_at = None
        self._source = world.source_position()
        self._midpoint_pose = None

    def step(self) -> PlaybackStep:
        """Advance to the next event time and return what is due then."""
        t = self.schedule.next_time()
        world = self.world
        with self.lock:
            world.advance(t - world.t)
            pose = world.base_transform()
            linear, angular = world.robot.linear, world.robot.angular
            tour_done = world.tour.done and not world.under_command
        outputs = []
        for event in self.schedule.take_due(t):
            if event.kind == ODOMETRY:
                outputs.append(OdometrySample(t, pose, linear, angular))
            elif event.kind == PACKET_MIDPOINT:
                self._midpoint_pose = pose
            elif event.kind == AUDIO_PACKET:
                start_s = event.index * self.schedule.packet_s
                frames = world.render_audio(start_s, self.packet_samples, self._midpoint_pose or pose)
                outputs.append(AudioPacket(start_s, frames))
            elif event.kind == IMAGE:
                outputs.append(self._camera_frame(t, pose))
            elif event.kind == GROUND_TRUTH:
                outputs.append(GroundTruth(t, self._source, list(world.scenario.wireless)))
        completed = tour_done and self.tour_done_at is None and bool(world.scenario.tour) and self.run_tour
        if completed:
            self.tour_done_at = t
        return PlaybackStep(t, outputs, completed)

    def _camera_frame(self, t, pose) -> CameraFrame:
        res = self.world.render_image(pose)
        if self.encoding == 'mono8':
            pixels = res.gray
        elif res.bayer is not None:  # bayer_*8: the raw mosaic, as a camera driver sends it
            pixels = res.bayer
        else:
            pixels = res.image_bgr
        return CameraFrame(t, pixels, list(res.visible_ids))

    def finished(self, t: float, stop_after_tour: bool) -> bool:
        """Whether the run is over at ``t`` (s): past ``max_duration_s``, or the tour's end delay."""
        if (stop_after_tour and self.tour_done_at is not None
                and t >= self.tour_done_at + self.end_delay_s):
            return True
        return self.max_duration_s > 0 and t >= self.max_duration_s
