# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
CPU per received message of rclpy's executors and of a raw subscription, in the same run.

A publisher process sends ``--messages`` nav_msgs/Odometry (reliable, 1 kHz) to a subscriber process with
a trivial callback, once per variant: the single-threaded executor and the events executor, each spun one
callback per ``spin_once``; the events executor with a raw subscription (the serialized bytes, as
`ros.pose_input` subscribes to odometry); and that spun a whole step per call
(``spin_until_future_complete`` with a timeout, as `ros.node_runner` does). Each subscriber prints the
CPU seconds of its process (all threads: DDS, deserialisation, executor) per message after the first
``--skip``: the per-message overhead every callback of a node pays before its own work. Run with
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and your ``ROS_DOMAIN_ID``:
``python bench/executor_cost.py [--messages 6000] [--skip 1000]``.
"""

import argparse
from pathlib import Path
import subprocess
import sys
import time

sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine_line import machine_line  # noqa: E402

TOPIC = 'executor_cost'
#: s between two messages of the publisher (1 kHz: faster than a node's inputs, slower than DDS's limit)
PUBLISH_PERIOD_S = 1e-3


def qos():
    """Return the reliable QoS profile of both ends."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    return QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)


#: variant -> (executor, spun a whole step per call, raw subscription)
VARIANTS = {'single': ('single', False, False), 'events': ('events', False, False),
            'events-raw': ('events', False, True), 'events-step-raw': ('events', True, True)}


def subscribe(kind, n, skip):
    """Receive ``n`` messages as variant ``kind`` (`VARIANTS`); print CPU us per message after ``skip``."""
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.task import Future
    executor_kind, whole_step, raw = VARIANTS[kind]
    rclpy.init()
    node = rclpy.create_node(f'executor_cost_{kind.replace("-", "_")}')
    got = [0]
    node.create_subscription(Odometry, TOPIC, lambda m: got.__setitem__(0, got[0] + 1), qos(), raw=raw)
    if executor_kind == 'events':
        from rclpy.experimental import EventsExecutor
        executor = EventsExecutor()
    else:
        from rclpy.executors import SingleThreadedExecutor
        executor = SingleThreadedExecutor()
    executor.add_node(node)
    never = Future()
    cpu0 = None
    deadline = time.monotonic() + 120.0
    while got[0] < n and time.monotonic() < deadline:
        if whole_step:
            executor.spin_until_future_complete(never, timeout_sec=0.1)
        else:
            executor.spin_once(timeout_sec=0.1)
        if cpu0 is None and got[0] >= skip:
            cpu0, first = time.process_time(), got[0]
    if cpu0 is None or got[0] <= first:
        print(f'{kind}: only {got[0]} messages received')
        return
    per = 1e6 * (time.process_time() - cpu0) / (got[0] - first)
    print(f'  {kind}: {per:.0f} us CPU per message ({got[0] - first} messages)')


def publish(n):
    """Send ``n`` messages once a subscriber is there."""
    import rclpy
    from nav_msgs.msg import Odometry
    rclpy.init()
    node = rclpy.create_node('executor_cost_publisher')
    pub = node.create_publisher(Odometry, TOPIC, qos())
    while pub.get_subscription_count() == 0:
        time.sleep(0.05)
    time.sleep(0.5)
    msg = Odometry()
    for _ in range(n + 500):  # a margin: the subscriber stops at n
        pub.publish(msg)
        time.sleep(PUBLISH_PERIOD_S)
    time.sleep(1.0)


def main(argv=None):
    """Run every variant against a publisher each (module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[1])
    ap.add_argument('--messages', type=int, default=6000)
    ap.add_argument('--skip', type=int, default=1000, help='messages before the CPU is counted')
    ap.add_argument('--role', choices=tuple(VARIANTS) + ('publisher',), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.role == 'publisher':
        return publish(args.messages)
    if args.role:
        return subscribe(args.role, args.messages, args.skip)
    print(machine_line())
    me = [sys.executable, __file__, '--messages', str(args.messages), '--skip', str(args.skip)]
    cost = {}
    for kind in VARIANTS:
        sub = subprocess.Popen(me + ['--role', kind], stdout=subprocess.PIPE, text=True)
        pub = subprocess.Popen(me + ['--role', 'publisher'])
        out, _ = sub.communicate(timeout=300)
        pub.wait(300)
        print(out.rstrip())
        words = out.split()
        cost[kind] = float(words[words.index('us') - 1]) if 'us' in words else float('nan')
    print(f'  events / single-threaded: {cost["events"] / cost["single"]:.2f}; raw / message: '
          f'{cost["events-raw"] / cost["events"]:.2f}; whole steps / one callback per spin: '
          f'{cost["events-step-raw"] / cost["events-raw"]:.2f}; the nodes\' way / single-threaded: '
          f'{cost["events-step-raw"] / cost["single"]:.2f}')
    print('  ' + machine_line())
    return 0


if __name__ == '__main__':
    sys.exit(main())
