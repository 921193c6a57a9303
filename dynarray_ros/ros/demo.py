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
"""

import argparse
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import time

import numpy as np

from dynarray_ros.core.array_config import ArrayConfigError, default_array_file, load_array_config
from dynarray_ros.simulation.simulation_scenario import (default_scenario_file, load_scenario, ScenarioError,
                                                         SimulatedWorld)

NODES = ('mic_localizer', 'source_localizer', 'simulator')


# --------------------------------------------------------------------------------------------- picture

def save_evidence_picture(path, grid, log_odds, truth=None, estimate=None, microphones=None,
                          robot_path=None, title=''):
    """
    Save top (x-y) and side (x-z) maximum projections of an evidence grid as a PNG.

    The colour is each cell's log-odds relative to the grid's maximum (clipped to [0, 1]): after many
    updates the probabilities of a whole region saturate at 1, the log-odds keep their contrast.

    Parameters
    ----------
    path : str or Path
        Output file.
    grid : GridSpec
        The grid of ``probability``.
    log_odds : ndarray (n_cells,)
        Evidence per cell (C order over x, y, z).
    truth, estimate : array_like (3,), optional
        True and estimated source positions, m.
    microphones : dict[str, array_like (3,)], optional
        Microphone positions to mark (e.g. the wireless ones), m.
    robot_path : array_like (n, 2 or 3), optional
        Robot base positions over the run, m.
    title : str
        Figure title.

    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    lo_ = np.asarray(log_odds, dtype=float)
    peak = float(lo_.max())
    vol = (np.clip(lo_ / peak, 0.0, 1.0) if peak > 0 else np.zeros_like(lo_)).reshape(grid.shape)
    lo, hi = np.asarray(grid.min, dtype=float), np.asarray(grid.max, dtype=float)
    fig, axes = plt.subplots(1, 2, figsize=(12, 5.2), gridspec_kw={'width_ratios': [1, 1]})
    views = [(axes[0], vol.max(axis=2), (0, 1), 'top view (max over z)', 'y (m)'),
             (axes[1], vol.max(axis=1), (0, 2), 'side view (max over y)', 'z (m)')]
    for ax, img, (a, b), name, ylabel in views:
        im = ax.imshow(img.T, origin='lower', extent=(lo[a], hi[a], lo[b], hi[b]), cmap='magma',
                       vmin=0.0, vmax=1.0, aspect='equal', interpolation='nearest')
        if robot_path is not None and len(robot_path):
            rp = np.asarray(robot_path, dtype=float)
            if rp.shape[1] == 2:
                rp = np.column_stack([rp, np.zeros(len(rp))])
            ax.plot(rp[:, a], rp[:, b], '-', color='deepskyblue', lw=1.2, label='robot path')
        for i, (n, p) in enumerate(sorted((microphones or {}).items())):
            p = np.asarray(p, dtype=float)
            ax.plot(p[a], p[b], '^', color='lime', ms=8, mec='k', label='microphones' if i == 0 else None)
            ax.annotate(n, (p[a], p[b]), textcoords='offset points', xytext=(4, 4), color='lime', fontsize=7)
        if truth is not None:
            ax.plot(truth[a], truth[b], '*', color='white', ms=14, mec='k', label='true source')
        if estimate is not None:
            ax.plot(estimate[a], estimate[b], 'x', color='cyan', ms=11, mew=2.5, label='estimate')
        ax.set_xlabel('x (m)')
        ax.set_ylabel(ylabel)
        ax.set_title(name)
        ax.set_xlim(lo[a], hi[a])
        ax.set_ylim(lo[b], hi[b])
    axes[0].legend(loc='lower left', fontsize=7, framealpha=0.6)
    fig.colorbar(im, ax=axes, shrink=0.8, label='evidence (log-odds / maximum)')
    if title:
        fig.suptitle(title)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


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
    from dynarray_ros.core.microphone import KnownMicrophone
    from dynarray_ros.vision.mic_localization import MicLocalizer
    from dynarray_ros.vision.mic_tracking import TrackerSettings

    world = SimulatedWorld(scenario, config)
    mics = MicLocalizer(config, camera=world.camera, tracker=TrackerSettings(mic_timeout_s=2.0))
    loc = SourceLocalizer.from_config(config)
    robot = [m for m in config.microphones if m.mount == 'robot']
    T = config.packet_samples / config.sample_rate
    img_dt = 1.0 / scenario.camera.rate_hz
    next_img, n, path, best = 0.5 * img_dt, 0, [], None
    t_wall = time.monotonic()
    end_delay = 1.0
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
        known = dict(mics.known(start))
        for m in robot:
            known[m.name] = KnownMicrophone(m.name, m.channel, pose.apply(m.position), 0.005)
        result = loc.process_packet(frames, world.channel_names, start, known)
        if result.used and result.clusters:
            best = result.clusters[0]
        world.advance(start + T - world.t)
        n += 1
        if n % 20 == 0 and best is not None:
            print('t = %5.1f s, stop %d/%d, microphones %s: estimate [%.2f, %.2f, %.2f]'
                  % (world.t, min(world.tour.index + 1, len(world.tour.stops)), len(world.tour.stops),
                     ','.join(result.mic_ids), *best.centroid), flush=True)
        if world.tour.done and done_at is None:
            done_at = world.t
        if done_at is not None and world.t >= done_at + end_delay:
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


# --------------------------------------------------------------------------------------------- ROS

def node_command(name, ros_args=()):
    """Command line that starts executable ``name`` of this package, with ROS arguments ``ros_args``."""
    here = Path(sys.argv[0]).resolve().parent
    exe = here / name
    if exe.is_file() and os.access(exe, os.X_OK):
        cmd = [str(exe)]
    elif shutil.which('ros2'):
        cmd = ['ros2', 'run', 'dynarray_ros', name]
    else:
        cmd = [sys.executable, '-m', f'dynarray_ros.ros.{name}']
    return cmd + (['--ros-args', *ros_args] if ros_args else [])


def demo_environment(environ=None):
    """Environment for the demo's processes: loopback discovery and a private domain unless set."""
    env = dict(os.environ if environ is None else environ)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    if not env.get('ROS_DOMAIN_ID'):
        env['ROS_DOMAIN_ID'] = str(30 + os.getpid() % 60)
    env.setdefault('PYTHONUNBUFFERED', '1')
    return env


def _stop(procs):
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    deadline = time.monotonic() + 5.0
    for p in procs:
        try:
            p.wait(max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def run_ros(args, config, scenario, array_file, scenario_file):
    """Start the three node processes, follow the run over topics, report; return the exit status."""
    env = demo_environment()
    os.environ.update({k: env[k] for k in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_DOMAIN_ID')})
    import rclpy
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PointStamped
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import PointCloud2
    from visualization_msgs.msg import MarkerArray

    from dynarray_ros.ros import conversions as conv

    out = Path(args.output)
    logs = out / 'logs'
    logs.mkdir(parents=True, exist_ok=True)
    common = ['-p', f'array_file:={array_file}']
    extra = {
        'simulator': ['-p', f'scenario_file:={scenario_file}', '-p', f'rate_factor:={args.rate_factor}',
                      '-p', 'stop_after_tour:=true', '-p', 'end_delay:=1.5',
                      '-p', 'wait_for_subscribers:=30.0'],
        'source_localizer': ['-p', 'evidence_threshold:=0.5', '-p', 'evidence_period:=2.0',
                             '-p', 'evidence_intensity:=log_odds'],
        'mic_localizer': [],
    }
    print('ROS_DOMAIN_ID=%s ROS_AUTOMATIC_DISCOVERY_RANGE=%s'
          % (env['ROS_DOMAIN_ID'], env['ROS_AUTOMATIC_DISCOVERY_RANGE']))
    rclpy.init()
    node = Node('dynarray_demo')
    state = {'source': None, 'source_stamp': None, 'n_source': 0, 'truth': None, 'wireless': {},
             'path': [], 'evidence': None, 'last_source_wall': None}

    def on_source(msg):
        state['source'] = np.array([msg.point.x, msg.point.y, msg.point.z])
        state['source_stamp'] = conv.time_to_seconds(msg.header.stamp)
        state['n_source'] += 1
        state['last_source_wall'] = time.monotonic()

    def on_truth(msg):
        state['truth'] = np.array([msg.point.x, msg.point.y, msg.point.z])

    def on_mics(msg):
        for m in msg.markers:
            if m.ns == 'microphones' and m.action == m.ADD:
                p = m.pose.position
                state['wireless'][m.text] = np.array([p.x, p.y, p.z])

    def on_odom(msg):
        p = msg.pose.pose.position
        if not state['path'] or np.hypot(p.x - state['path'][-1][0], p.y - state['path'][-1][1]) > 0.02:
            state['path'].append((p.x, p.y, 0.0))

    def on_evidence(msg):
        state['evidence'] = msg

    def on_diag(msg):
        for st in msg.status:
            state.setdefault('diag', {})[st.name.split(': ')[-1]] = conv.diagnostic_values(st)

    latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                         reliability=ReliabilityPolicy.RELIABLE)
    node.create_subscription(PointStamped, 'source', on_source, 10)
    node.create_subscription(PointStamped, 'ground_truth/source', on_truth, latched)
    node.create_subscription(MarkerArray, 'microphones', on_mics, 10)
    node.create_subscription(Odometry, 'odom', on_odom, 50)
    node.create_subscription(PointCloud2, 'evidence_grid', on_evidence, latched)
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 50)

    procs = []
    status = 1
    try:
        for name in NODES:
            cmd = node_command(name, common + extra[name])
            log = open(logs / f'{name}.log', 'w')
            procs.append(subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT))
            print('started %s: %s' % (name, ' '.join(cmd)), flush=True)
        sim = procs[-1]
        t0 = time.monotonic()
        last_print = t0
        while time.monotonic() - t0 < args.timeout:
            rclpy.spin_once(node, timeout_sec=0.05)
            if any(p.poll() not in (None, 0) for p in procs):
                bad = [n for n, p in zip(NODES, procs) if p.poll() not in (None, 0)]
                print('process failed: %s (logs in %s)' % (', '.join(bad), logs), file=sys.stderr)
                return 1
            if time.monotonic() - last_print > 5.0 and state['source'] is not None:
                last_print = time.monotonic()
                err = '' if state['truth'] is None else ', error %.3f m' % np.linalg.norm(
                    state['source'] - state['truth'])
                print('%5.1f s: %d estimates, latest [%.2f, %.2f, %.2f]%s; microphones located: %s'
                      % (last_print - t0, state['n_source'], *state['source'], err,
                         ', '.join(sorted(state['wireless'])) or 'none'), flush=True)
            if sim.poll() is not None:
                break
        else:
            print('timed out after %.0f s' % args.timeout, file=sys.stderr)
            return 1
        # the fusion node may still be working through its queue: wait until estimates stop coming
        quiet = time.monotonic()
        while time.monotonic() - quiet < 2.0:
            before = state['n_source']
            rclpy.spin_once(node, timeout_sec=0.1)
            if state['n_source'] != before:
                quiet = time.monotonic()
        if state['source'] is None or state['truth'] is None:
            print('no source estimate or no ground truth received (logs in %s)' % logs, file=sys.stderr)
            return 1
        print('%d source estimates over the tour' % state['n_source'])
        diag = state.get('diag', {})
        sim, fusion = diag.get('simulator', {}), diag.get('source_localizer', {})
        if sim:
            print('simulator: achieved rate factor %s (asked %.1f)'
                  % (sim.get('achieved rate factor', '?'), args.rate_factor))
        if fusion:
            print('source_localizer: %s packets received, %s used, processing median %s s'
                  % (fusion.get('audio packets received', '?'), fusion.get('packets used', '?'),
                     fusion.get('processing latency median (s)', '?')))
        err = _report(state['source'], state['truth'], args.tolerance)
        if state['evidence'] is not None:
            cloud = conv.cloud_fields(state['evidence'], ('x', 'y', 'z', 'intensity'))
            log_odds = np.zeros(config.grid.n_cells)  # cells below the display threshold: no evidence
            idx = config.grid.index_of(cloud[:, :3])
            ok = idx >= 0
            log_odds[idx[ok]] = cloud[ok, 3]
            save_evidence_picture(out / 'evidence_grid.png', config.grid, log_odds, state['truth'],
                                  state['source'], state['wireless'], np.array(state['path']),
                                  'dynarray_ros demo (3 ROS nodes): error %.3f m' % err)
            print('picture: %s' % (out / 'evidence_grid.png'))
        status = 0 if err <= args.tolerance else 3
        return status
    finally:
        _stop(procs)
        node.destroy_node()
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
    print('scenario %s: source at %s m, %d wireless microphones, %d tour stops'
          % (scenario_file, scenario.source.position.tolist(), len(scenario.wireless), len(scenario.tour)))
    if opts.core_only:
        return run_core_only(opts, config, scenario)
    return run_ros(opts, config, scenario, array_file, scenario_file)


if __name__ == '__main__':
    sys.exit(main())
