# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Node processes of a command: the private environment, the command line of an executable, stopping."""

import sys
import time

from dynarray_ros.ros import node_processes
from dynarray_ros.ros.node_processes import NodeProcesses, node_command, private_environment


def test_private_environment_keeps_what_is_set_and_fills_in_the_rest():
    env = private_environment({'PATH': '/bin'})
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST' and env['PYTHONUNBUFFERED'] == '1'
    assert 30 <= int(env['ROS_DOMAIN_ID']) < 90 and env['PATH'] == '/bin'
    env = private_environment({'ROS_DOMAIN_ID': '162', 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'})
    assert env['ROS_DOMAIN_ID'] == '162' and env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SUBNET'


def test_an_executable_next_to_the_command_comes_first(tmp_path, monkeypatch):
    exe = tmp_path / 'simulator'
    exe.write_text('#!/bin/sh\n')
    exe.chmod(0o755)
    monkeypatch.setattr(sys, 'argv', [str(tmp_path / 'demo')])
    assert node_command('simulator', ['-p', 'a:=1']) == [str(exe), '--ros-args', '-p', 'a:=1']
    monkeypatch.setattr(node_processes.shutil, 'which', lambda name: None)
    assert node_command('mic_localizer') == [sys.executable, '-m', 'dynarray_ros.ros.mic_localizer']


def test_processes_log_to_their_files_and_stop(tmp_path, monkeypatch):
    script = tmp_path / 'sleeper'
    script.write_text('#!/bin/sh\necho started\nexec sleep 30\n')
    script.chmod(0o755)
    monkeypatch.setattr(sys, 'argv', [str(tmp_path / 'demo')])
    procs = NodeProcesses({'PATH': '/usr/bin:/bin'}, tmp_path / 'logs')
    procs.start('sleeper')
    log = tmp_path / 'logs' / 'sleeper.log'
    end = time.monotonic() + 10.0
    while not log.read_text() and time.monotonic() < end:
        time.sleep(0.02)
    assert log.read_text().startswith('started')
    assert not procs.exited('sleeper') and procs.failed() == []
    procs.stop()
    assert procs.exited('sleeper')
