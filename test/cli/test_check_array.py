# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""``check_array``: what the loader understood of a good file; the key and exit status 2 for bad ones."""

import copy
from pathlib import Path
import subprocess
import sys

import pytest
import yaml

from dynarray_ros.cli.check_array import EXIT_REFUSED, main, pair_counts, report, TUNING_CLASSES
from dynarray_ros.core.array_config import load_array_config, parse_array_config, TUNING_SECTIONS
from dynarray_ros.core.spatial_grid import GridTooLargeError

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / 'config' / 'array.yaml'


@pytest.fixture
def doc():
    return yaml.safe_load(SHIPPED.read_text())


def _write(tmp_path, doc, name='array.yaml'):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(doc))
    return path


def test_shipped_file_is_reported(capsys):
    assert main([str(SHIPPED)]) == 0
    out = capsys.readouterr().out
    assert 'microphones: 4 on 4 channels' in out
    assert 'robot_left   channel 0   robot     position [0, 0.15, 1.2] m (base frame)' in out
    assert 'wireless_a   channel 2   fiducial  marker id 7, offset [0, -0.1, 0] m (marker frame), ' \
           'marker 0.12 m' in out
    assert 'pairs: 6: 1 robot-robot (every packet), 5 with a wireless microphone' in out
    assert 'grid: 60 x 60 x 30 = 108000 cells of 0.1 m' in out
    grid = load_array_config(SHIPPED).grid
    assert f'memory: {grid.memory_bytes(6) / 1e6:.1f} MB with all 6 pairs cached' in out
    assert 'tuning: none' in out


def test_pairs_count_robot_and_wireless_microphones(doc):
    doc['microphones'].append({'name': 'robot_top', 'channel': 4, 'mount': 'robot',
                               'position': [0.0, 0.0, 1.4]})
    doc['microphones'].append({'name': 'robot_twin', 'channel': 5, 'mount': 'robot',
                               'position': [0.0, 0.0, 1.4]})
    cfg = parse_array_config(doc)
    robot, wireless, dropped = pair_counts(cfg, 1e-3)
    # 4 robot microphones: 6 pairs, one of them at zero distance; 2 wireless ones: 15 - 6 = 9 pairs
    assert (robot, wireless) == (5, 9)
    assert [(a, b) for a, b, _ in dropped] == [('robot_top', 'robot_twin')]


def test_marker_size_tuning_and_warnings_are_reported(tmp_path, doc, capsys):
    doc['microphones'][3]['size'] = 0.08
    doc['microphones'][2]['latency'] = 0.0034
    doc['tuning'] = {'likelihood': {'band_low_hz': 300.0}, 'tracker': {'gate_sigma': 5.0}}
    doc['microphones'][0]['gain_db'] = 3
    assert main([str(_write(tmp_path, doc))]) == 0
    out = capsys.readouterr().out
    assert 'marker 0.08 m (own size)' in out
    assert 'latency 3.400 ms (removed before GCC-PHAT)' in out
    assert out.count('latency') == 1  # only the microphone that has one
    assert "  likelihood: band_low_hz=300.0" in out and "  tracker: gate_sigma=5.0" in out
    assert 'warning: microphones[0].gain_db: unknown key (ignored)' in out


BAD = [
    ('sample_rate', None, 'sample_rate: missing'),
    ('packet_samples', 0, 'packet_samples: must be >= 1'),
    ('frames', {'world': 'odom', 'base': 'odom'}, 'frames.base: must differ'),
    ('fiducials', {'dictionary': 'DICT_4X4_51', 'size': 0.12}, 'fiducials.dictionary'),
    ('microphones', [{'name': 'a', 'channel': 0, 'mount': 'fiducial'}],
     "microphones[0].fiducial_id: missing for mount 'fiducial'"),
    ('grid', {'min': [0, 0, 0], 'max': [1, 1, 1.05], 'resolution': 0.1}, 'grid: '),
    ('tuning', {'likelihood': {'band_lo_hz': 300.0}}, 'tuning.likelihood.band_lo_hz'),
    ('tuning', {'tracker': {'gate_sigma': -1.0}}, 'tuning.tracker.gate_sigma'),
    ('tuning', {'speed': {}}, 'tuning.speed: unknown section'),
]


@pytest.mark.parametrize('key,value,message', BAD, ids=[m for _, _, m in BAD])
def test_bad_file_names_the_key_and_exits_2(tmp_path, doc, capsys, key, value, message):
    bad = copy.deepcopy(doc)
    bad[key] = value
    path = _write(tmp_path, bad)
    assert main([str(path)]) == EXIT_REFUSED == 2
    captured = capsys.readouterr()
    assert captured.out == ''
    assert captured.err.startswith(f'check_array: {path}: ')
    assert message in captured.err, captured.err


def test_unreadable_and_non_yaml_files_exit_2(tmp_path, capsys):
    assert main([str(tmp_path / 'absent.yaml')]) == 2
    assert 'cannot read the array file' in capsys.readouterr().err
    broken = tmp_path / 'broken.yaml'
    broken.write_text('sample_rate: [1, 2\n')
    assert main([str(broken)]) == 2
    assert 'not valid YAML' in capsys.readouterr().err


def test_grid_too_large_for_memory_exits_2(tmp_path, doc, capsys):
    doc['grid'] = {'min': [-50.0, -50.0, 0.0], 'max': [50.0, 50.0, 10.0], 'resolution': 0.01}
    path = _write(tmp_path, doc)
    with pytest.raises(GridTooLargeError):
        report(load_array_config(path), budget_bytes=10 ** 9)
    assert main([str(path)]) == 2
    assert 'use a coarser resolution or a smaller box' in capsys.readouterr().err


def test_every_tuning_section_has_its_settings_class():
    assert set(TUNING_CLASSES) == set(TUNING_SECTIONS)
    assert all(cls.SECTION == section for section, cls in TUNING_CLASSES.items())


def _run(command, path):
    return subprocess.run([*command, str(path)], cwd=ROOT, capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize('how', ['module', 'installed'])
def test_runs_as_a_program_without_ros(tmp_path, doc, installed, how):
    # a separate process: the exit status and streams a user sees (the installed entry point when built)
    command = [sys.executable, '-m', 'dynarray_ros.cli.check_array'] if how == 'module' else \
        [str(installed('check_array'))]
    good = _run(command, SHIPPED)
    assert good.returncode == 0 and 'pairs: 6' in good.stdout, good.stderr
    del doc['grid']
    bad = _run(command, _write(tmp_path, doc))
    assert bad.returncode == 2 and 'grid: missing' in bad.stderr and bad.stdout == '', bad.stderr
