# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
A robot team on the evaluation scenes: N robots in one room share evidence through the team core.

Each scene is ``scenes.random_scene(seed)`` (the paper's section IV.B conditions: reverberant shoebox
room, RT60 0.3-0.5 s, SNR 10 dB, one source) with N robots, each with its own 2 microphones (0.3 m apart,
1.2 m high) recording 10 packets at each of its ``n_locations`` locations, all inside its own sector of
the room: the sectors are the N equal angles around the room centre, the first one centred on the
scene's first robot location. The scene's wireless microphones (0.5-3 m from that location) are known
to robot 0 only (as when only its camera sees them).

Each robot runs its own ``SourceLocalizer``; every ``interval_packets`` packets its
``team_evidence.ContributionBuilder`` makes an increment, which goes through the byte layout
(``team_packet.encode`` / ``decode``, the bytes counted) into every other robot's ``TeamLedger``. The
robot's estimate *alone* is its own grid's best source; its *team* estimate is the best source of its own
grid plus its ledger's team sum, refined with its floor-reflection store, which holds its own and the
team-mates' geometries (they come with the increments). All positions world frame, m.
"""

from dataclasses import dataclass, replace
import math
from typing import List

import numpy as np

from dynarray_ros.acoustics.source_extraction import ExtractionSettings
from dynarray_ros.acoustics.source_localization import SourceLocalizer
from dynarray_ros.acoustics.team_evidence import DEFAULT_STEP
from dynarray_ros.acoustics.team_member import TeamMember
from dynarray_ros.acoustics.team_packet import decode, encode, SNAPSHOT, TeamMessage
from dynarray_ros.evaluation.scenes import build_acoustic_scene, random_scene, record_scene

#: robot locations are this far from the walls, the source and each other (m), as ``scenes.random_scene``
WALL_MARGIN_M = 0.8
APART_M = 1.0
#: tries at placing one robot's locations in its sector before the seed is given up
PLACEMENT_TRIES = 20000
#: packets per increment: 5 packets of 2048 samples at 11025 Hz are 0.93 s, about 1 s
INTERVAL_PACKETS = 5


@dataclass
class RobotOutcome:
    """One robot of a team scene: errors alone and with the team (m), bytes of its increments and snapshot."""

    alone_error: float
    team_error: float
    alone_estimate: object
    team_estimate: object
    increment_bytes: List[int]
    snapshot_bytes: int = 0


@dataclass
class TeamOutcome:
    """One team scene: per robot outcomes, the true source (3,) m and the robots' paths (n, n_loc, 3)."""

    seed: int
    robots: List[RobotOutcome]
    source: np.ndarray
    paths: np.ndarray
    team_log_odds: np.ndarray = None

    @property
    def team_error(self) -> float:
        """Team error of robot 0, whose ledger holds every team-mate's evidence (m)."""
        return self.robots[0].team_error


def _in_sector(xy, centre, half_width):
    a = math.atan2(xy[1], xy[0]) - centre
    return abs(math.atan2(math.sin(a), math.cos(a))) <= half_width


def team_poses(scene, n_robots, n_locations, rng):
    """
    Poses (n_robots, n_locations, 3) x, y (m), yaw (rad): robot r in sector r (module docstring).

    Robot 0 starts at the scene's first location; every location keeps ``WALL_MARGIN_M`` from the
    walls and ``APART_M`` from the source and the other locations of all robots.
    """
    half = scene.room_dimensions[:2] / 2
    first = scene.robot_poses[0]
    centre0 = math.atan2(first[1], first[0])
    width = math.pi / n_robots
    placed = [first]
    out = []
    for r in range(n_robots):
        centre = centre0 + 2 * math.pi * r / n_robots
        poses = [first] if r == 0 else []
        for _ in range(PLACEMENT_TRIES):
            if len(poses) == n_locations:
                break
            xy = rng.uniform(-half + WALL_MARGIN_M, half - WALL_MARGIN_M)
            if not _in_sector(xy, centre, width) or np.linalg.norm(xy - scene.source_position[:2]) < APART_M:
                continue
            if any(np.linalg.norm(xy - p[:2]) < APART_M for p in placed):
                continue
            pose = np.array([xy[0], xy[1], rng.uniform(-math.pi, math.pi)])
            poses.append(pose)
            placed.append(pose)
        if len(poses) < n_locations:
            raise RuntimeError(f'could not place robot {r} of scene {scene.seed} in its sector')
        out.append(np.array(poses))
    return np.array(out)


def robot_scenes(seed, n_robots=3, n_locations=4, **scene_kwargs):
    """
    One ``EvaluationScene`` per robot of team scene ``seed``: same room and source, own poses.

    Robot 0's scene has the 2 wireless microphones, the others none.
    """
    base = random_scene(seed, n_locations=n_locations, n_wireless=2, **scene_kwargs)
    poses = team_poses(base, n_robots, n_locations, np.random.default_rng([int(seed), 0x7EA]))
    none = np.zeros((0, 3))
    out = [replace(base, robot_poses=poses[0])]
    for r in range(1, n_robots):
        out.append(replace(base, robot_poses=poses[r], wireless_names=[], wireless_positions=none,
                           wireless_reported=none))
    return out


def _increment_messages(member, scene, recordings, interval_packets, wireless):
    """Process one robot's recordings; yield its encoded increments (bytes) as they fall due."""
    names = scene.channel_names
    n = 0
    for k, stamps, packets in recordings:
        known = scene.known_microphones(k, wireless)
        for stamp, frames in zip(stamps, packets):
            member.localizer.process_packet(frames, names, stamp, known)
            member.after_packet(stamp)
            n += 1
            if n % interval_packets == 0:
                yield encode(member.flush(stamp))


def _error(clusters, truth):
    if not clusters:
        return None, math.inf
    c = np.asarray(clusters[0].centroid, float)
    return c, float(np.linalg.norm(c - truth))


def record_team(seed, n_robots=3, n_locations=4):
    """Return the robots' scenes (``robot_scenes``) and each one's recordings (``scenes.record_scene``)."""
    per_robot = robot_scenes(seed, n_robots, n_locations)
    return per_robot, [record_scene(scene, build_acoustic_scene(scene)) for scene in per_robot]


def run_team_scene(per_robot, recordings, wireless=True, interval_packets=INTERVAL_PACKETS, bits=8,
                   step=DEFAULT_STEP, serialized=None, **settings):
    """
    Localize a team scene (``record_team`` output) alone and as a team; returns a ``TeamOutcome``.

    ``wireless``: robot 0 also knows the scene's 2 wireless microphones. ``bits``, ``step``: the
    increments' integer width and quantization step (``team_evidence.ContributionBuilder``).
    ``serialized``: callable(TeamMessage) -> bytes on the wire (None: the layout's bytes).
    ``settings``: ``SourceLocalizer`` settings dataclasses by keyword.
    """
    grid = per_robot[0].grid
    members, sizes = [], []
    for r, scene in enumerate(per_robot):
        loc = SourceLocalizer(grid, scene.sample_rate, speed_of_sound=scene.speed_of_sound,
                              extraction=ExtractionSettings(every_packet=False), **settings)
        # the interval is counted in packets here (``flush``), not in stamps
        members.append(TeamMember(loc, f'robot{r + 1}', 'map', interval_s=math.inf, bits=bits, step=step))
        sizes.append([])
    for r, scene in enumerate(per_robot):
        for data in _increment_messages(members[r], scene, recordings[r], interval_packets, wireless):
            message = decode(data)
            sizes[r].append(len(data) if serialized is None else serialized(message))
            for other, member in enumerate(members):
                if other != r:
                    member.receive(message, 0.0)
    truth = per_robot[0].source_position
    robots = []
    for r, member in enumerate(members):
        alone, e_alone = _error(member.localizer.sources(), truth)
        team, e_team = _error(member.sources(), truth)
        snapshot = TeamMessage(SNAPSHOT, member.signature, [member.builder.own_entry(0.0)])
        n_snapshot = len(encode(snapshot)) if serialized is None else serialized(snapshot)
        robots.append(RobotOutcome(e_alone, e_team, alone, team, sizes[r], n_snapshot))
    return TeamOutcome(per_robot[0].seed, robots, truth, np.array([s.robot_poses for s in per_robot]),
                       members[0].team_log_odds())


def report_team_scene(seed, n_robots, output, wireless=False):
    """
    Run team scene ``seed`` with ``n_robots`` and print each robot's error alone and the team's.

    Saves the team grid's picture (every robot's path) to ``output``/team_evidence.png; returns the
    ``TeamOutcome``.
    """
    from pathlib import Path

    from dynarray_ros.evaluation.evidence_picture import save_evidence_picture
    per_robot, recordings = record_team(seed, n_robots)
    out = run_team_scene(per_robot, recordings, wireless=wireless)
    print('team scene %d: source at [%.2f, %.2f, %.2f] m, %d robots, 2 microphones each%s'
          % (seed, *out.source, n_robots, ', robot1 also 2 wireless' if wireless else ''))
    for r, robot in enumerate(out.robots):
        print('robot%d alone: error %.3f m; with the team: %.3f m'
              % (r + 1, robot.alone_error, robot.team_error))
    print('team estimate: [%.2f, %.2f, %.2f] m, error %.3f m'
          % (*out.robots[0].team_estimate, out.team_error))
    path = Path(output) / 'team_evidence.png'
    save_evidence_picture(path, per_robot[0].grid, out.team_log_odds, out.source, out.robots[0].team_estimate,
                          None, {f'robot{r + 1} path': p[:, :2] for r, p in enumerate(out.paths)},
                          'dynarray_ros team of %d robots: error %.3f m' % (n_robots, out.team_error))
    print('picture: %s' % path)
    return out
