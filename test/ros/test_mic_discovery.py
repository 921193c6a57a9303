# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Microphone discovery: the rotate-until-seen controller alone, then end to end over topics.

End to end: the installed ``simulator`` (no tour: the robot only obeys ``cmd_vel``), ``mic_localizer`` and
``mic_discovery`` run as separate processes. The wireless microphones stand behind the robot's start
heading, so it has to turn to see them: it must find both, stop turning (zero angular velocity in the
odometry, constant yaw) before a full turn, and publish the result. With an array file that lists a third
wireless microphone that is nowhere in the room, the robot turns a full turn, stops and reports it missing.
``cmd_vel`` is geometry_msgs/TwistStamped by default and plain Twist with ``cmd_vel_stamped`` false on both
ends; the robot is driven either way.
"""

import json
import math
import time

import numpy as np
import pytest
import yaml

from conftest import DOMAIN_ID  # noqa: F401 - importing conftest makes sure the DDS environment is set
from dynarray_ros.vision.discovery import DiscoveryController

# ------------------------------------------------------------------------------------------ controller


def test_controller_stops_when_all_found_and_integrates_unwrapped_yaw():
    c = DiscoveryController(['a', 'b'], angular_speed=0.5, grace_s=0.0)
    yaw, t = 3.0, 0.0
    assert c.update(t, yaw) == 0.5
    # turn across the +-pi wrap: the rotation must accumulate, not jump by 2 pi
    for _ in range(10):
        t += 0.1
        yaw = (yaw + 0.05 + math.pi) % (2 * math.pi) - math.pi
        assert c.update(t, yaw) == 0.5
    assert c.turned == pytest.approx(0.5, abs=1e-9)
    c.saw(['b', 'stranger'], t)
    assert c.update(t + 0.1, yaw) == 0.5 and c.missing == ['a']
    c.saw(['a'], t + 0.2)
    assert c.update(t + 0.3, yaw) == 0.0 and c.done
    r = c.report()
    assert r.found == ['b', 'a'] and r.missing == [] and r.unexpected == ['stranger']
    assert r.reason == 'all found'
    assert c.update(t + 1.0, yaw + 1.0) == 0.0  # done stays done


def test_controller_gives_up_after_a_full_turn_plus_grace():
    c = DiscoveryController(['a', 'b'], angular_speed=-1.0, grace_s=0.5)
    c.saw(['a'], 0.0)
    yaw, t = 0.0, 0.0
    commands = []
    while not c.done and t < 20:
        commands.append(c.update(t, yaw))
        yaw -= 0.1 * abs(commands[-1])
        t += 0.1
    r = c.report()
    assert r.reason == 'full turn' and r.missing == ['b'] and r.found == ['a']
    assert 2 * math.pi <= r.turned_rad < 2 * math.pi + 0.15
    # it holds still during the grace period, then finishes
    assert commands[-1] == 0.0 and commands[0] == -1.0
    assert 6.2 < t < 7.5


def test_controller_times_out_and_rejects_bad_settings():
    c = DiscoveryController(['a'], timeout_s=1.0)
    c.update(0.0, None)
    assert c.update(1.5, None) == 0.0 and c.report().reason == 'timeout'
    with pytest.raises(ValueError, match='no wireless microphone'):
        DiscoveryController([])
    with pytest.raises(ValueError, match='angular_speed'):
        DiscoveryController(['a'], angular_speed=0.0)


# ------------------------------------------------------------------------------------------ end to end


def _scenario(path):
    cam = [0.1, 0.0, 1.05]   # the camera above the robot's start pose (array file mount)
    data = {
        'seed': 3,
        'room': {'dimensions': [7.0, 7.0, 3.0], 'origin': [-3.5, -3.5, 0.0], 'rt60': 0.2, 'max_images': 200},
        'source': {'position': [1.5, 1.0, 1.0], 'signal': 'noise', 'level_db': 65.0},
        'noise': {'ambient_db': 35.0, 'diffuse_directions': 8},
        'camera': {'width': 640, 'height': 480, 'fx': 520.0, 'fy': 520.0, 'rate_hz': 4.0, 'pixel_noise': 2.0},
        'robot': {'start': {'position': [0.0, 0.0], 'yaw': 0.0}, 'max_angular_speed': 1.5},
        # behind the start heading: bearings 125 and -125 deg, 1.8 m and 2.1 m away
        'wireless_microphones': [
            {'name': 'wireless_a', 'marker_position': [1.8 * math.cos(2.18), 1.8 * math.sin(2.18), 1.1],
             'face_towards': cam},
            {'name': 'wireless_b', 'marker_position': [2.1 * math.cos(-2.18), 2.1 * math.sin(-2.18), 1.0],
             'face_towards': cam}],
        'tour': [],
    }
    path.write_text(yaml.safe_dump(data))
    return str(path)


def _array_with_absent_microphone(path):
    from dynarray_ros.core.array_config import default_array_file
    data = yaml.safe_load(open(default_array_file()))
    data['microphones'].append({'name': 'wireless_c', 'channel': 4, 'mount': 'fiducial', 'fiducial_id': 9,
                                'offset': [0.0, -0.1, 0.0]})
    path.write_text(yaml.safe_dump(data))
    return str(path)


class _Watcher:
    def __init__(self, node):
        from nav_msgs.msg import Odometry
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from std_msgs.msg import String
        self.result = None
        self.odom = []   # (wall time, yaw, angular z)
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                             reliability=ReliabilityPolicy.RELIABLE)
        node.create_subscription(String, 'discovery/result', self._on_result, latched)
        node.create_subscription(Odometry, 'odom', self._on_odom, 50)

    def _on_result(self, msg):
        self.result = json.loads(msg.data)

    def _on_odom(self, msg):
        q = msg.pose.pose.orientation
        yaw = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))
        self.odom.append((time.monotonic(), yaw, msg.twist.twist.angular.z))


def _cmd_vel_types(node):
    return {t for name, types in node.get_topic_names_and_types() if name == '/cmd_vel' for t in types}


def _run(ros_process, ros_node, tmp_path, array_file=None, timeout=60.0, stamped=None):
    pytest.importorskip('rclpy')
    scenario = _scenario(tmp_path / 'scenario.yaml')
    common = {'array_file': array_file} if array_file else {}
    drive = {} if stamped is None else {'cmd_vel_stamped': stamped}   # None: both ends' default
    node, spin_until = ros_node('discovery_watcher')
    watch = _Watcher(node)
    ros_process('mic_localizer', params=dict(common, mic_timeout=30.0))
    ros_process('simulator', params=dict(common, **drive, scenario_file=scenario, run_tour=False,
                                         wait_for_subscribers=0.0, cmd_vel_timeout=0.3))
    disc = ros_process('mic_discovery', params=dict(common, **drive, angular_speed=0.8, grace=1.5,
                                                    start_delay=2.0))
    assert spin_until(lambda: watch.result is not None, timeout), \
        f'no discovery result within {timeout} s:\n{disc.log()}'
    expected = 'geometry_msgs/msg/Twist' if stamped is False else 'geometry_msgs/msg/TwistStamped'
    assert _cmd_vel_types(node) == {expected}
    t_done = time.monotonic()
    spin_until(lambda: False, 2.5)   # watch the robot after the result
    after = [(yaw, w) for t, yaw, w in watch.odom if t > t_done + 1.0]
    assert after, 'no odometry after the result'
    yaws = np.unwrap([a for a, _ in after])
    assert max(abs(w) for _, w in after) < 1e-6, 'the robot is still commanded to turn'
    assert np.ptp(yaws) < 1e-3, 'the robot kept turning after the discovery finished'
    assert disc.running(), 'mic_discovery exited'
    return watch.result, disc


@pytest.mark.ros
@pytest.mark.slow
def test_discovery_finds_both_microphones_and_stops(ros_process, ros_node, tmp_path):
    result, disc = _run(ros_process, ros_node, tmp_path)
    assert result['reason'] == 'all found', disc.log()
    assert sorted(result['found']) == ['wireless_a', 'wireless_b'] and result['missing'] == []
    assert result['complete'] is True
    # wireless_b stands at -125 deg: turning counter-clockwise it comes into view after about 235 - 32 deg
    assert math.radians(180) < result['turned_rad'] < 2 * math.pi
    assert 'discovery finished (all found)' in disc.log()


@pytest.mark.ros
@pytest.mark.slow
def test_discovery_reports_a_microphone_it_cannot_find(ros_process, ros_node, tmp_path):
    array = _array_with_absent_microphone(tmp_path / 'array.yaml')
    result, disc = _run(ros_process, ros_node, tmp_path, array_file=array)
    assert result['reason'] == 'full turn', disc.log()
    assert sorted(result['found']) == ['wireless_a', 'wireless_b']
    assert result['missing'] == ['wireless_c'] and result['complete'] is False
    assert 2 * math.pi <= result['turned_rad'] < 2 * math.pi + 0.5
    assert 'missing wireless_c' in disc.log()


@pytest.mark.ros
@pytest.mark.slow
def test_discovery_drives_with_plain_twist_when_both_ends_say_so(ros_process, ros_node, tmp_path):
    result, disc = _run(ros_process, ros_node, tmp_path, stamped=False)
    assert result['reason'] == 'all found', disc.log()
    assert sorted(result['found']) == ['wireless_a', 'wireless_b']
    assert math.radians(180) < result['turned_rad'] < 2 * math.pi
