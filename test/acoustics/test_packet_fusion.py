# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""acoustics.packet_fusion: microphones at the packet stamp, outcome counted, source and evidence decided."""

import threading
import time
from types import SimpleNamespace

import numpy as np

from dynarray_ros.acoustics.packet_fusion import FusionOutput, PacketFusion, reason_kind
from dynarray_ros.acoustics.packet_queue import QueuedPacket
from dynarray_ros.acoustics.source_localization import SourceLocalizer
from dynarray_ros.acoustics.wireless_microphones import LOCATED
from dynarray_ros.core.array_config import load_array_config
from dynarray_ros.core.diagnostics import Diagnostics
from dynarray_ros.core.geometry import PoseBuffer, Transform

WIRELESS = {'wireless_a': [1.5, 1.0, 0.8], 'wireless_b': [-1.0, 2.0, 0.5]}


class Recorder:
    """Collects what the fusion logs and warns about."""

    def __init__(self):
        self.logs, self.warnings = [], []

    def log(self, level, text):
        self.logs.append((level, text))

    def warn(self, key, message):
        self.warnings.append((key, message))


def _fusion(period=None, clock=time.monotonic):
    cfg = load_array_config()
    poses = PoseBuffer(tolerance_s=0.05)
    rec = Recorder()
    diag = Diagnostics('test')
    fusion = PacketFusion(SourceLocalizer.from_config(cfg), cfg, poses, threading.Condition(), diag,
                          rec.log, rec.warn, period=period, clock=clock)
    return fusion, cfg, poses, diag, rec


def _located(fusion, cfg, poses):
    for t in (0.0, 5.0):
        poses.add(t, Transform.identity())
    channels = {m.name: m.channel for m in cfg.microphones}
    for name, position in WIRELESS.items():
        fusion.sighting(LOCATED, name, channels[name], 0.5, 'odom', np.array(position), 0.01)


def _packet(cfg, stamp, rng):
    return QueuedPacket(stamp, rng.normal(size=(len(cfg.names), cfg.packet_samples)), list(cfg.names), 0.0)


def _fused(fusion, cfg, stamp, rng, evidence_period=1.0):
    return fusion.process(_packet(cfg, stamp, rng), 0.005, 5.0, evidence_period)


def test_a_packet_without_known_microphones_is_counted_not_used():
    fusion, cfg, _, diag, rec = _fusion()
    assert fusion.needs_odometry
    assert _fused(fusion, cfg, 1.0, np.random.default_rng(0)) is None
    assert diag.get('packets without odometry') == 1 and diag.get('packets not used') == 1
    reason = diag.values['last reason not used']
    assert diag.get('not used: ' + reason_kind(reason)) == 1 and diag.get('packets used') == 0
    assert diag.rate('processed packets', time.monotonic()) > 0.0
    assert rec.logs  # the geometry verdict of no known microphones is new: logged once


def test_evidence_copies_follow_the_packet_stamps_and_wall_time_and_restart_after_a_reset():
    wall = [100.0]
    fusion, cfg, poses, diag, rec = _fusion(clock=lambda: wall[0])
    rng = np.random.default_rng(1)
    _located(fusion, cfg, poses)
    out = _fused(fusion, cfg, 1.0, rng)
    assert out is not None and out.evidence.shape == (cfg.grid.n_cells,)
    np.testing.assert_array_equal(out.evidence, fusion.localizer.evidence.log_odds)
    assert out.evidence is not fusion.localizer.evidence.log_odds            # a copy
    assert diag.get('packets used') == 1
    assert set(diag.values['microphones in use'].split(', ')) == set(cfg.names)
    wall[0] += 0.5
    assert _fused(fusion, cfg, 1.5, rng).evidence is None          # 0.5 s of stamps: not due
    assert _fused(fusion, cfg, 2.0, rng).evidence is None          # 1 s of stamps, 0.5 s of wall time:
    wall[0] += 0.5                                                 # a fast replay waits for the wall
    assert _fused(fusion, cfg, 2.1, rng).evidence is not None      # 1 s of both since the last copy
    wall[0] += 5.0
    assert _fused(fusion, cfg, 2.5, rng).evidence is None          # a slow replay waits for the stamps
    assert _fused(fusion, cfg, 3.1, rng).evidence is not None
    fusion.reset()
    assert diag.get('resets') == 1 and fusion.localizer.evidence.n_updates == 0
    assert _fused(fusion, cfg, 3.2, rng).evidence is not None      # a reset restarts the throttle
    fusion.sample_diagnostics()
    assert diag.values['wireless microphones seen'] == 'wireless_a, wireless_b'
    assert diag.values['evidence updates'] == '1'
    # the shipped array file lists the robot's fan; its packets had wireless pairs, so no prominence yet
    assert diag.values['ego-noise'].startswith('not measured yet')


def test_sources_are_extracted_by_wall_time_and_the_newest_evidence_at_last():
    fusion, cfg, poses, diag, _ = _fusion(period=3600.0)
    rng = np.random.default_rng(2)
    _located(fusion, cfg, poses)
    first = _fused(fusion, cfg, 1.0, rng)
    assert first.extracted and first.clusters and first.packet.stamp == 1.0   # the first packet: at once
    later = [_fused(fusion, cfg, 1.0 + 0.186 * k, rng) for k in range(1, 4)]
    assert [o.extracted for o in later] == [False] * 3 and all(o.clusters is None for o in later)
    assert diag.get('packets used') == 4 and diag.get('extractions') == 1
    assert fusion.extract_pending(time.monotonic()) is None                  # within the period
    trailing = fusion.extract_pending(time.monotonic() + 3600.0)
    assert trailing.extracted and trailing.packet is later[-1].packet and trailing.evidence is None
    np.testing.assert_allclose(trailing.clusters[0].centroid, fusion.localizer.sources()[0].centroid)
    assert fusion.extract_pending(time.monotonic() + 7200.0) is None        # nothing new since
    assert diag.get('extractions') == 2 and diag.latencies['extraction'].count == 2


def test_period_zero_extracts_after_every_used_packet():
    fusion, cfg, poses, diag, _ = _fusion(period=0.0)
    rng = np.random.default_rng(3)
    _located(fusion, cfg, poses)
    outs = [_fused(fusion, cfg, 1.0 + 0.186 * k, rng) for k in range(3)]
    assert all(o.extracted and o.clusters for o in outs) and diag.get('extractions') == 3
    assert fusion.extract_pending(time.monotonic() + 1.0) is None


def test_sightings_are_counted_or_warned_about():
    fusion, _, _, diag, rec = _fusion()
    fusion.sighting(LOCATED, 'stranger', 42, 1.0, 'odom', np.zeros(3), 0.01)
    assert [key for key, _ in rec.warnings] == ['unknown microphones'] and fusion.wireless.names() == []
    fusion.sighting(LOCATED, 'wireless_a', 2, 1.0, 'map', np.zeros(3), 0.01)       # not the world frame
    assert rec.warnings[-1][0] == 'microphones in wrong frame'
    fusion.sighting(LOCATED, 'wireless_a', 2, 1.0, 'odom', np.zeros(3), 0.01)
    assert fusion.wireless.names() == ['wireless_a'] and len(rec.warnings) == 2


def test_the_source_is_the_best_cluster_when_it_passes_the_threshold():
    best = SimpleNamespace(log_likelihood=3.0, centroid=np.array([1.0, 2.0, 0.5]))
    out = FusionOutput([best, SimpleNamespace(log_likelihood=1.0)])
    assert out.source(3.0) is best and out.source(3.5) is None
    assert FusionOutput([]).source(-1e9) is None and FusionOutput([]).extracted
    assert FusionOutput(None).source(-1e9) is None and not FusionOutput(None).extracted
    fusion, _, _, diag, _ = _fusion()
    fusion.source_published(best)
    assert diag.get('sources published') == 1 and diag.values['best source'] == '[1.00, 2.00, 0.50] L_c=3.0'


def test_reason_kind_drops_the_details():
    assert reason_kind('too few microphones with known positions (2 < 3): a, b') == \
        'too few microphones with known positions'
    assert reason_kind('no valid pair; all coincident') == 'no valid pair'
    assert reason_kind('plain') == 'plain'
