# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Playback of a world through its sensor schedule: outputs, midpoint poses, pixels, the end of the run."""

from types import SimpleNamespace

import numpy as np

from dynarray_ros.simulation.sensor_playback import (AudioPacket, CameraFrame, GroundTruth, OdometrySample,
                                                     SensorPlayback)
from dynarray_ros.simulation.sensor_schedule import SensorSchedule


class FakeWorld:
    """Duck-typed SimulatedWorld: the pose is the time it was taken; the tour ends at ``tour_end``."""

    def __init__(self, tour_end=1.0, tour=('stop',)):
        self.t = 0.0
        self.tour_end = tour_end
        self.robot = SimpleNamespace(linear=0.25, angular=-0.5)
        self.under_command = False
        self.scenario = SimpleNamespace(wireless=['w_a'], tour=list(tour))
        self.rendered = []

    @property
    def tour(self):
        return SimpleNamespace(done=self.t >= self.tour_end)

    def advance(self, dt):
        self.t += dt

    def base_transform(self):
        return SimpleNamespace(t=self.t)

    def source_position(self):
        return np.array([1.0, 2.0, 3.0])

    def render_audio(self, start_s, n, pose):
        self.rendered.append((start_s, pose.t))
        return np.full((2, n), start_s, dtype=np.float32)

    def render_image(self, pose):
        return SimpleNamespace(gray=np.zeros((2, 2), np.uint8), bayer=None,
                               image_bgr=np.zeros((2, 2, 3), np.uint8), visible_ids=[7])


def _playback(world, encoding='mono8', **kw):
    # periods that binary floating point holds exactly: event times compare exactly too
    return SensorPlayback(world, SensorSchedule(0.25, 0.125, 0.5, 1.0), 4, encoding, run_tour=True, **kw)


def test_outputs_of_each_kind_at_their_times():
    world = FakeWorld()
    pb = _playback(world)
    steps = [pb.step() for _ in range(6)]
    assert [s.t for s in steps] == [0.0, 0.125, 0.25, 0.375, 0.5, 0.625]
    kinds = [[type(o).__name__ for o in s.outputs] for s in steps]
    assert kinds[0] == ['OdometrySample', 'GroundTruth']
    assert kinds[2] == ['OdometrySample', 'CameraFrame', 'AudioPacket']
    odom = steps[1].outputs[0]
    assert isinstance(odom, OdometrySample) and (odom.linear, odom.angular) == (0.25, -0.5)
    truth = steps[0].outputs[1]
    assert isinstance(truth, GroundTruth) and truth.wireless == ['w_a'] and truth.source.tolist() == [1, 2, 3]
    image = steps[2].outputs[1]
    assert isinstance(image, CameraFrame) and image.pixels.shape == (2, 2) and image.visible_ids == [7]


def test_packets_are_rendered_at_the_midpoint_pose_and_follow_each_other():
    world = FakeWorld()
    pb = _playback(world)
    packets = []
    while len(packets) < 3:
        packets += [o for o in pb.step().outputs if isinstance(o, AudioPacket)]
    assert [p.start_s for p in packets] == [0.0, 0.25, 0.5]
    # packet n is rendered at its midpoint (n + 0.5) 0.25 s, though it is due at (n + 1) 0.25 s
    assert [pose_t for _, pose_t in world.rendered] == [0.125, 0.375, 0.625]


def test_colour_encodings_send_bgr_pixels():
    world = FakeWorld()
    pb = _playback(world, encoding='bgr8')
    frames = []
    while not frames:
        frames = [o for o in pb.step().outputs if isinstance(o, CameraFrame)]
    assert frames[0].pixels.shape == (2, 2, 3)


def test_the_tour_ends_once_and_the_run_after_the_end_delay():
    world = FakeWorld(tour_end=1.0)
    pb = _playback(world, end_delay_s=0.5)
    completed = []
    while True:
        step = pb.step()
        if step.tour_completed:
            completed.append(step.t)
        if pb.finished(step.t, stop_after_tour=True):
            break
    assert completed == [1.0] and step.t == 1.5
    assert not pb.finished(step.t, stop_after_tour=False)


def test_without_a_tour_only_max_duration_ends_the_run():
    world = FakeWorld(tour_end=0.0, tour=())
    pb = _playback(world, max_duration_s=0.3)
    steps = [pb.step() for _ in range(4)]
    assert not any(s.tour_completed for s in steps) and pb.tour_done_at is None
    assert [pb.finished(s.t, True) for s in steps] == [False, False, False, True]
