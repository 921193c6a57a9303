# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
``demo --robots N``: N simulated robots in one room, each with its own nodes in ``/robot1 .. /robotN``.

Robot k plays entry k - 1 of the team scenario's ``team`` section (default ``config/scenario_team.yaml``:
one room, source and pair of wireless microphones, each robot touring its own part of the room). Per robot
three processes in its namespace, as in the single-robot demo: a ``simulator`` (``robot_index`` k - 1;
``audio``, ``odom``, ``image_raw``, ``camera_info`` of that robot alone), a ``mic_localizer`` (the wireless
microphones that robot's camera sees) and a ``source_localizer`` in team mode (``robot_id``), sharing its
evidence on the team topics. One simulator process per robot: a robot's rendering is independent of the
others' (only the scene is shared), so the team's rendering spreads over the cores and a robot can stop
or restart alone. ``--clock-offset S`` runs robot 2's clock S seconds ahead.

Once every tour is over the demo prints each robot's error alone (``source_alone``) and with the team
(``source``), and saves robot 1's team grid (``evidence_grid``) with every robot's path to
``<output>/team_evidence.png``. With ``--core-only`` the evaluation team scene ``--seed`` runs through the
team core in this process.
"""

import os
from pathlib import Path
import sys
import time

import numpy as np

# wall s between progress lines, and without a new estimate once the simulators are done
PROGRESS_PERIOD_S = 5.0
QUIET_S = 3.0
# wall s each simulator waits for its robot's nodes before its clock starts (slow starts under load)
SUBSCRIBER_WAIT_S = 60.0


def robot_names(n):
    """Namespaces of a team of ``n`` robots: robot1 .. robotN."""
    return [f'robot{r + 1}' for r in range(n)]


def team_node_arguments(args, array_file, scenario_file):
    """
    Return the ROS arguments of every robot's nodes: {(robot, node): arguments}.

    They are the single-robot demo's plus the robot's namespace, its index in the scenario's team and
    (robot 2) the clock offset.
    """
    from dynarray_ros.ros.demo import node_arguments
    base = node_arguments(args, array_file, scenario_file)
    out = {}
    for k, name in enumerate(robot_names(args.robots)):
        offset = args.clock_offset if k == 1 else 0.0
        extra = {'simulator': ['-p', f'robot_index:={k}', '-p', f'clock_offset:={offset}',
                               '-p', f'wait_for_subscribers:={SUBSCRIBER_WAIT_S}'],
                 'source_localizer': ['-p', f'robot_id:={name}'],
                 'mic_localizer': []}
        for node, ros_args in base.items():
            out[(name, node)] = ['-r', f'__ns:=/{name}'] + ros_args + extra[node]
    return out


class _Team:
    """One `DemoMonitor` per robot namespace (plus its ``source_alone``), spun by one executor."""

    def __init__(self, names):
        from rclpy.executors import SingleThreadedExecutor
        from geometry_msgs.msg import PointStamped
        from dynarray_ros.ros.demo_monitor import DemoMonitor
        self.monitors = {n: DemoMonitor(f'dynarray_team_demo_{n}', namespace=f'/{n}') for n in names}
        self.alone = dict.fromkeys(names)
        self.executor = SingleThreadedExecutor()
        for n, m in self.monitors.items():
            m.create_subscription(PointStamped, 'source_alone', self._alone_callback(n), 10)
            self.executor.add_node(m)

    def _alone_callback(self, name):
        from dynarray_ros.ros.codecs.sources import point_stamped_to_position
        from dynarray_ros.ros.codecs.stamps import ConversionError

        def on_alone(msg):
            try:
                self.alone[name] = point_stamped_to_position(msg)[1]
            except ConversionError:
                return
        return on_alone

    def spin(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.05, max(0.0, end - time.monotonic())))

    def n_source(self):
        return sum(m.n_source for m in self.monitors.values())

    def spin_until_quiet(self, quiet_s):
        quiet, before = time.monotonic(), self.n_source()
        while time.monotonic() - quiet < quiet_s:
            self.spin(0.1)
            if self.n_source() != before:
                quiet, before = time.monotonic(), self.n_source()

    def destroy(self):
        for m in self.monitors.values():
            self.executor.remove_node(m)
            m.destroy_node()


def _follow(team, procs, args):
    """Spin until every simulator exits; None then, else the exit status of a failed or timed-out run."""
    t0 = last = time.monotonic()
    sims = [label for label in procs.procs if label.endswith('_simulator')]
    while time.monotonic() - t0 < args.timeout:
        team.spin(0.2)
        bad = procs.failed()
        if bad:
            print('process failed: %s (logs in %s)' % (', '.join(bad), procs.log_dir), file=sys.stderr)
            return 1
        if time.monotonic() - last > PROGRESS_PERIOD_S:
            last = time.monotonic()
            print('%5.1f s: estimates %s' % (last - t0, ', '.join(
                '%s %d' % (n, m.n_source) for n, m in team.monitors.items())), flush=True)
        if all(procs.exited(s) for s in sims):
            return None
    print('timed out after %.0f s' % args.timeout, file=sys.stderr)
    return 1


def _error(p, truth):
    return float(np.linalg.norm(np.asarray(p) - truth)) if p is not None else float('inf')


def _report(team, config, out):
    """Print each robot's errors, save robot 1's team grid with every path; return robot 1's team error."""
    from dynarray_ros.evaluation.evidence_picture import save_evidence_picture
    first = next(iter(team.monitors.values()))
    if first.truth is None:
        print('no ground truth received (logs in %s)' % (out / 'logs'), file=sys.stderr)
        return float('inf')
    truth = np.asarray(first.truth)
    print('true source: [%6.3f, %6.3f, %6.3f] m' % tuple(truth))
    for n, m in team.monitors.items():
        print('%s alone: error %.3f m; with the team: %.3f m; wireless microphones its camera located: %s'
              % (n, _error(team.alone[n], truth), _error(m.source, truth), ', '.join(sorted(m.wireless))
                 or 'none'))
    team_error = _error(first.source, truth)
    print('team estimate (robot1): error %.3f m' % team_error)
    values = first.evidence_log_odds(config.grid)
    if values is not None:
        paths = {f'{n} path': np.array(m.path)[:, :2] for n, m in team.monitors.items() if m.path}
        wireless = {k: v for m in team.monitors.values() for k, v in m.wireless.items()}
        save_evidence_picture(out / 'team_evidence.png', config.grid, values, truth, first.source, wireless,
                              paths, 'dynarray_ros team of %d simulated robots (%d ROS nodes): error %.3f m'
                              % (len(team.monitors), 3 * len(team.monitors), team_error))
        print('picture: %s' % (out / 'team_evidence.png'))
    return team_error


def run_team_ros(args, config, array_file, scenario_file):
    """Start every robot's three nodes, follow the tours, report; return the exit status."""
    from dynarray_ros.ros.node_processes import NodeProcesses, private_environment
    env = private_environment()
    os.environ.update({k: env[k] for k in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_DOMAIN_ID')})
    import rclpy

    out = Path(args.output)
    print('ROS_DOMAIN_ID=%s: a team of %d simulated robots from %s'
          % (env['ROS_DOMAIN_ID'], args.robots, scenario_file), flush=True)
    rclpy.init()
    team = _Team(robot_names(args.robots))
    procs = NodeProcesses(env, out / 'logs')
    try:
        for (name, node), ros_args in team_node_arguments(args, array_file, scenario_file).items():
            cmd = procs.start(node, ros_args, label=f'{name}_{node}')
            print('started %s: %s' % (name, ' '.join(cmd)), flush=True)
        status = _follow(team, procs, args)
        if status is not None:
            return status
        team.spin_until_quiet(QUIET_S)
        return 0 if _report(team, config, out) <= args.tolerance else 3
    finally:
        procs.stop()
        team.destroy()
        rclpy.try_shutdown()
