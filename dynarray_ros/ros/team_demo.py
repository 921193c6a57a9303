# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
``demo --robots N``: a team of N fusion nodes, one per namespace ``/robot1 .. /robotN``, over DDS.

Team scene ``--seed`` (``evaluation.team_trials``: one reverberant room and source, each robot with its own
2 microphones touring its own part of the room) is rendered in this process and played to the nodes
(`ros.team_playback`: audio and odometry per namespace); each ``source_localizer`` runs in team mode
(``robot_id``), shares its evidence on the team topics and publishes its team estimate (``source``) and its
own (``source_alone``). The demo prints each robot's error alone and with the team, and saves robot 1's
team grid (its ``evidence_grid``) with every robot's path to ``<output>/team_evidence.png``. With
``--core-only`` the same scene runs through the team core in this process.
"""

import os
from pathlib import Path
import time

# wall s to wait for the nodes' subscriptions, and between two robots' locations
CONNECT_TIMEOUT_S = 60.0
LOCATION_PAUSE_S = 0.2
# wall s without a new estimate once every packet is in before the run counts as complete
QUIET_S = 3.0


def _spin_until(node, predicate, timeout):
    import rclpy
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        rclpy.spin_once(node, timeout_sec=0.05)
    return predicate()


def _start_nodes(procs, args, array_file, names):
    for r in names:
        ros_args = ['-r', f'__ns:=/{r}', '-p', f'array_file:={array_file}', '-p', f'robot_id:={r}',
                    '-p', 'queue_size:=100000', '-p', 'evidence_threshold:=0.5',
                    '-p', 'evidence_intensity:=log_odds', '-p', 'evidence_period:=2.0']
        cmd = procs.start('source_localizer', ros_args, label=f'{r}_source_localizer')
        print('started %s: %s' % (r, ' '.join(cmd)), flush=True)


def _report(config, per_robot, robots, out):
    from dynarray_ros.evaluation.evidence_picture import save_evidence_picture
    truth = per_robot[0].source_position
    for rb in robots:
        team, alone = rb.errors(truth)
        print('%s alone: error %.3f m; with the team: %.3f m' % (rb.name, alone, team))
    team_error = robots[0].errors(truth)[0]
    values = robots[0].evidence_values(config.grid)
    if values is not None:
        paths = {f'{rb.name} path': rb.scene.robot_poses[:, :2] for rb in robots}
        save_evidence_picture(out / 'team_evidence.png', config.grid, values, truth, robots[0].source, None,
                              paths, 'dynarray_ros team of %d ROS nodes: error %.3f m'
                              % (len(robots), team_error))
        print('picture: %s' % (out / 'team_evidence.png'))
    return team_error


def run_team_ros(args, config, array_file):
    """Start one fusion node per robot, play the team scene to them, report; return the exit status."""
    from dynarray_ros.evaluation.team_trials import record_team
    from dynarray_ros.ros.node_processes import NodeProcesses, private_environment
    env = private_environment()
    os.environ.update({k: env[k] for k in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_DOMAIN_ID')})
    import rclpy
    from dynarray_ros.ros.team_playback import RobotPlayback

    out = Path(args.output)
    per_robot, recordings = record_team(args.seed, args.robots)
    names = [f'robot{r + 1}' for r in range(args.robots)]
    print('team scene %d: source at [%.2f, %.2f, %.2f] m, %d robots with their own 2 microphones'
          % (args.seed, *per_robot[0].source_position, args.robots), flush=True)
    rclpy.init()
    node = rclpy.create_node('dynarray_team_demo')
    procs = NodeProcesses(env, out / 'logs')
    try:
        _start_nodes(procs, args, array_file, names)
        robots = [RobotPlayback(node, n, s, rec, frame=config.world_frame)
                  for n, s, rec in zip(names, per_robot, recordings)]
        if not _spin_until(node, lambda: all(rb.connected() for rb in robots), CONNECT_TIMEOUT_S):
            print('the fusion nodes did not come up (logs in %s)' % (out / 'logs'))
            return 1
        for k in range(per_robot[0].n_locations):
            for rb in robots:
                rb.play(k)
                _spin_until(node, lambda: False, LOCATION_PAUSE_S)
        # every packet but a stream's first gives an estimate
        n_packets = per_robot[0].n_locations * per_robot[0].packets_per_location - 1
        _spin_until(node, lambda: all(rb.n_source >= n_packets for rb in robots), args.timeout)
        _spin_until(node, lambda: False, QUIET_S)
        return 0 if _report(config, per_robot, robots, out) <= args.tolerance else 3
    finally:
        procs.stop()
        node.destroy_node()
        rclpy.try_shutdown()
