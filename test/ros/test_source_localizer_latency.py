# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""The installed fusion node applies the array file's ``latency`` keys and reports them in /diagnostics."""

from pathlib import Path

import pytest
import yaml

pytest.importorskip('rclpy')

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402

from dynarray_ros.ros.codecs.diagnostics import diagnostic_values  # noqa: E402

pytestmark = [pytest.mark.ros]

ROOT = Path(__file__).resolve().parents[2]
SL = 'source_localizer'


def _array_file(tmp_path, latencies):
    doc = yaml.safe_load((ROOT / 'config' / 'array.yaml').read_text(encoding='utf-8'))
    for mic in doc['microphones']:
        if mic['name'] in latencies:
            mic['latency'] = latencies[mic['name']]
    path = tmp_path / 'array.yaml'
    path.write_text(yaml.safe_dump(doc))
    return path


def test_node_reports_the_latencies_it_removes(ros_process, ros_node, tmp_path):
    path = _array_file(tmp_path, {'wireless_a': 0.0031, 'wireless_b': 0.00175})
    fusion = ros_process(SL, {'array_file': str(path), 'diagnostics_period': 0.2})
    node, spin_until = ros_node('latency_driver')
    seen = {}

    def on_diag(msg):
        for s in msg.status:
            seen[s.name.split(': ')[-1]] = diagnostic_values(s)

    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 100)
    assert spin_until(lambda: 'channel latencies' in seen.get(SL, {}), 40.0), fusion.log()
    assert seen[SL]['channel latencies'] == 'wireless_a 3.100 ms, wireless_b 1.750 ms'
    # the shipped array file lists the robot's fan: the node reports whether it is heard (no packet yet)
    assert seen[SL]['ego-noise'].startswith('not measured yet')


def test_a_latency_out_of_bounds_refuses_the_array_file(ros_process, tmp_path):
    fusion = ros_process(SL, {'array_file': str(_array_file(tmp_path, {'wireless_a': 3.0}))})
    assert fusion.wait(40.0) != 0
    assert 'microphones[2].latency' in fusion.log()
