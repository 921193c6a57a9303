# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The end-to-end demonstration: a simulated robot localizes a sound source with a dynamic microphone array.

``demo`` starts the ``simulator``, ``mic_localizer`` and ``source_localizer`` executables as separate
processes (the installed ones next to this executable, else ``ros2 run``, else ``python -m``), with
loopback-only discovery and a private ``ROS_DOMAIN_ID`` unless the environment sets them. The simulated
robot drives the scenario's tour (four locations by default); the demo listens to ``source`` and
``ground_truth/source``, prints the estimate next to the truth and the error, and saves a picture of the
evidence grid (top and side max projections with the microphones, the robot's path, truth and estimate)
to ``--output`` (default ``out/demo``). Exit status 0 when the final estimate is within ``--tolerance``.

``demo --core-only`` runs the same scene through the ROS-free core in this process (no ROS needed).
``demo --robots N`` runs N simulated robots in one room (the team scenario, default
``config/scenario_team.yaml``), each with its own simulator, mic_localizer and source_localizer in
``/robot1 ..`` (`ros.team_demo`; with ``--core-only`` the evaluation team scene ``--seed`` through the team
core in this process): each robot's error alone and the team's, and the team grid's picture with every
robot's path.
"""

import argparse
import os
from pathlib import Path
import sys
import time

import numpy as np

from dynarray_ros.core.array_config import ArrayConfigError, default_array_file, load_array_config
from dynarray_ros.core.package_files import config_file
from dynarray_ros.evaluation.evidence_picture import save_evidence_picture
from dynarray_ros.simulation.simulation_scenario import (default_scenario_file, load_scenario, ScenarioError,
                                                         SimulatedWorld)

# started in this order: the simulator last, once its subscribers are coming up
NODES = ('mic_localizer', 'source_localizer', 'simulator')
# the parameters file of the localizers (every image and packet processed)
REPLAY_PARAMETERS = 'replay.yaml'
# the scene of `demo --robots N` without --scenario: one room, a start pose and a tour per robot
TEAM_SCENARIO = 'scenario_team.yaml'
# wall s between progress lines while the tour runs
PROGRESS_PERIOD_S = 5.0
# wall s without a new estimate after the simulator exits before the run counts as complete
QUIET_S = 2.0
# the core-only run: a wireless microphone unseen this long (s) is dropped, as the mic_localizer node's
# default mic_timeout; the run ends this long (simulated s) after the tour, as the simulator's end_delay
CORE_MIC_TIMEOUT_S = 2.0
CORE_END_DELAY_S = 1.0
# a progress line every this many packets (about 3.7 s at 11025 Hz and 2048 samples per packet)
CORE_PROGRESS_PACKETS = 20


def _report(estimate, truth, tolerance):
    err = float(np.linalg.norm(np.asarray(estimate) - np.asarray(truth)))
    err2 = float(np.linalg.norm(np.asarray(estimate)[:2] - np.asarray(truth)[:2]))
    print('estimated source: [%6.3f, %6.3f, %6.3f] m' % tuple(estimate))
    print('true source:      [%6.3f, %6.3f, %6.3f] m' % tuple(truth))
    print('error: %.3f m (3D), %.3f m (2D); tolerance %.2f m -> %s'
          % (err, err2, tolerance, 'OK' if err <= tolerance else 'TOO LARGE'))
    return err


# --------------------------------------------------------------------------------------------- core only

def run_core_only(args, config, scenario):
    """Play the scene through the ROS-free core (same data flow as the nodes); return the exit status."""
    from dynarray_ros.acoustics.source_localization import SourceLocalizer
    from dynarray_ros.core.microphone import robot_and_wireless, ROBOT_MIC_SIGMA_M
    from dynarray_ros.vision.mic_localization import MicLocalizer
    from dynarray_ros.vision.mic_tracking import TrackerSettings

    world = SimulatedWorld(scenario, config)
    mics = MicLocalizer(config, camera=world.camera,
                        tracker=TrackerSettings(mic_timeout_s=CORE_MIC_TIMEOUT_S))
    loc = SourceLocalizer.from_config(config)
    robot = [(m.name, m.channel, m.position) for m in config.microphones if m.mount == 'robot']
    T = config.packet_samples / config.sample_rate
    img_dt = 1.0 / scenario.camera.rate_hz
    next_img, n, path, best = 0.5 * img_dt, 0, [], None
    t_wall = time.monotonic()
    done_at = None
    while True:
        start = n * T
        # images during this packet, then the packet itself with the robot microphones at mid-packet
        while next_img < start + T:
            world.advance(next_img - world.t)
            res = world.render_image()
            mics.process_image(res.gray, next_img, world.base_transform())
            next_img += img_dt
        world.advance(start + 0.5 * T - world.t)
        pose = world.base_transform()
        path.append(pose.translation.copy())
        frames = world.render_audio(start, config.packet_samples, pose)
        known = robot_and_wireless(robot, pose, ROBOT_MIC_SIGMA_M, mics.known(start).values())
        result = loc.process_packet(frames, world.channel_names, start, known)
        if result.used and result.clusters:
            best = result.clusters[0]
        world.advance(start + T - world.t)
        n += 1
        if n % CORE_PROGRESS_PACKETS == 0 and best is not None:
            print('t = %5.1f s, stop %d/%d, microphones %s: estimate [%.2f, %.2f, %.2f]'
                  % (world.t, min(world.tour.index + 1, len(world.tour.stops)), len(world.tour.stops),
                     ','.join(result.mic_ids), *best.centroid), flush=True)
        if world.tour.done and done_at is None:
            done_at = world.t
        if done_at is not None and world.t >= done_at + CORE_END_DELAY_S:
            break
    print('core-only run: %d packets (%.1f s simulated) in %.1f s' % (n, n * T, time.monotonic() - t_wall))
    if best is None:
        print('no source estimate', file=sys.stderr)
        return 1
    truth = world.source_position()
    err = _report(best.centroid, truth, args.tolerance)
    out = Path(args.output)
    wireless = {k: v.position for k, v in mics.known(n * T).items()}
    save_evidence_picture(out / 'evidence_grid.png', config.grid, loc.evidence.log_odds, truth,
                          best.centroid, wireless, np.array(path),
                          'dynarray_ros core-only demo: error %.3f m' % err)
    print('picture: %s' % (out / 'evidence_grid.png'))
    return 0 if err <= args.tolerance else 3


def run_team(args, config, array_file):
    """Run a team of ``args.robots`` robots (module docstring); return the exit status."""
    if not args.core_only:
        from dynarray_ros.ros.team_demo import run_team_ros
        scenario_file = args.scenario or str(config_file(TEAM_SCENARIO))
        try:
            team_size = load_scenario(scenario_file, config).team_size
        except ScenarioError as exc:
            print(f'demo: {exc}', file=sys.stderr)
            return 2
        if team_size < args.robots:
            print(f'demo: {scenario_file} describes {team_size} robot(s), not {args.robots}', file=sys.stderr)
            return 2
        return run_team_ros(args, config, array_file, scenario_file)
    from dynarray_ros.evaluation.team_trials import report_team_scene
    out = report_team_scene(args.seed, args.robots, args.output)
    return 0 if out.team_error <= args.tolerance else 3


# --------------------------------------------------------------------------------------------- ROS

def node_arguments(args, array_file, scenario_file):
    """ROS arguments of each node: the demo's files, the tour's end, the evidence the picture shows."""
    common = ['-p', f'array_file:={array_file}']
    # the localizers process every image and packet however fast the tour runs (config/replay.yaml's
    # queues and lag), on the simulator's stamps (no /clock): the answer does not depend on the load
    replay = ['--params-file', str(config_file(REPLAY_PARAMETERS)), '-p', 'use_sim_time:=false']
    extra = {
        'simulator': ['-p', f'scenario_file:={scenario_file}', '-p', f'rate_factor:={args.rate_factor}',
                      '-p', 'stop_after_tour:=true', '-p', 'end_delay:=1.5',
                      '-p', 'wait_for_subscribers:=30.0'],
        'source_localizer': replay + ['-p', 'evidence_threshold:=0.5', '-p', 'evidence_period:=2.0',
                                      '-p', 'evidence_intensity:=log_odds'],
        'mic_localizer': replay,
    }
    return {name: common + extra[name] for name in NODES}


def _follow(monitor, procs, args):
    """Spin until the simulator exits; None then, else the exit status of a failed or timed-out run."""
    import rclpy
    t0 = time.monotonic()
    last_print = t0
    while time.monotonic() - t0 < args.timeout:
        rclpy.spin_once(monitor, timeout_sec=0.05)
        bad = procs.failed()
        if bad:
            print('process failed: %s (logs in %s)' % (', '.join(bad), procs.log_dir), file=sys.stderr)
            return 1
        if time.monotonic() - last_print > PROGRESS_PERIOD_S and monitor.source is not None:
            last_print = time.monotonic()
            print(monitor.progress_line(last_print - t0), flush=True)
        if procs.exited('simulator'):
            return None
    print('timed out after %.0f s' % args.timeout, file=sys.stderr)
    return 1


def _conclude(monitor, args, config, out):
    """Report the final estimate against the truth and save the picture; return the exit status."""
    if monitor.source is None or monitor.truth is None:
        print('no source estimate or no ground truth received (logs in %s)' % (out / 'logs'), file=sys.stderr)
        return 1
    print('%d source estimates over the tour' % monitor.n_source)
    for line in monitor.summary_lines(args.rate_factor):
        print(line)
    err = _report(monitor.source, monitor.truth, args.tolerance)
    log_odds = monitor.evidence_log_odds(config.grid)
    if log_odds is not None:
        save_evidence_picture(out / 'evidence_grid.png', config.grid, log_odds, monitor.truth, monitor.source,
                              monitor.wireless, np.array(monitor.path),
                              'dynarray_ros demo (3 ROS nodes): error %.3f m' % err)
        print('picture: %s' % (out / 'evidence_grid.png'))
    return 0 if err <= args.tolerance else 3


def run_ros(args, config, scenario, array_file, scenario_file):
    """Start the three node processes, follow the run over topics, report; return the exit status."""
    from dynarray_ros.ros.node_processes import NodeProcesses, private_environment
    env = private_environment()
    os.environ.update({k: env[k] for k in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_DOMAIN_ID')})
    import rclpy
    from dynarray_ros.ros.demo_monitor import DemoMonitor

    out = Path(args.output)
    print('ROS_DOMAIN_ID=%s ROS_AUTOMATIC_DISCOVERY_RANGE=%s'
          % (env['ROS_DOMAIN_ID'], env['ROS_AUTOMATIC_DISCOVERY_RANGE']))
    rclpy.init()
    monitor = DemoMonitor()
    procs = NodeProcesses(env, out / 'logs')
    try:
        for name, ros_args in node_arguments(args, array_file, scenario_file).items():
            cmd = procs.start(name, ros_args)
            print('started %s: %s' % (name, ' '.join(cmd)), flush=True)
        status = _follow(monitor, procs, args)
        if status is not None:
            return status
        # the fusion node may still be working through its queue: wait until estimates stop coming
        monitor.spin_until_quiet(QUIET_S)
        return _conclude(monitor, args, config, out)
    finally:
        procs.stop()
        monitor.destroy_node()
        rclpy.try_shutdown()


def main(args=None):
    """Command line entry point: ``demo [--core-only] [--output DIR] [--rate-factor F] ...``."""
    parser = argparse.ArgumentParser(prog='demo', description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--output', default='out/demo', help='folder for the picture and logs')
    parser.add_argument('--core-only', action='store_true',
                        help='no ROS processes: run the core in-process')
    parser.add_argument('--rate-factor', type=float, default=1.0, help='simulated seconds per wall second')
    parser.add_argument('--scenario', default=None, help='scenario YAML (default: the installed one)')
    parser.add_argument('--array-file', default=None, help='array description YAML (default: installed)')
    parser.add_argument('--tolerance', type=float, default=0.25, help='success if the 3D error is below (m)')
    parser.add_argument('--timeout', type=float, default=300.0, help='give up after this many seconds')
    parser.add_argument('--robots', type=int, default=1, help='N > 1: a team of N robots sharing evidence')
    parser.add_argument('--seed', type=int, default=0, help='scene of the core-only team run (--robots)')
    parser.add_argument('--clock-offset', type=float, default=0.0,
                        help='team run (--robots): robot 2\'s clock is this far ahead (s)')
    argv = sys.argv[1:] if args is None else list(args)
    if '--ros-args' in argv:  # started through ros2 run / launch: ROS arguments are not ours
        argv = argv[:argv.index('--ros-args')]
    opts = parser.parse_args(argv)
    array_file = opts.array_file or str(default_array_file())
    scenario_file = opts.scenario or default_scenario_file()
    try:
        config = load_array_config(array_file)
        scenario = load_scenario(scenario_file, config)
    except (ArrayConfigError, ScenarioError) as exc:
        print(f'demo: {exc}', file=sys.stderr)
        return 2
    if opts.robots > 1:
        return run_team(opts, config, array_file)
    print('scenario %s: source at %s m, %d wireless microphones, %d tour stops'
          % (scenario_file, scenario.source.position.tolist(), len(scenario.wireless), len(scenario.tour)))
    if opts.core_only:
        return run_core_only(opts, config, scenario)
    return run_ros(opts, config, scenario, array_file, scenario_file)


if __name__ == '__main__':
    sys.exit(main())
