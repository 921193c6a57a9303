# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Capture stamps: exact spacing under jitter, drift tracking, steps on lost samples, ADC conventions."""

import numpy as np
import pytest

from dynarray_ros.audio.capture_clock import CaptureClock

FS = 11025
N = 2048
BLOCK_NS = N * 10 ** 9 / FS
T0 = 1_765_000_000 * 10 ** 9


def _run(clock, n_blocks, observe, lost_at=None, lost_blocks=0, flag=True, latest=None):
    """Feed ``n_blocks``; true start of block k is T0 + k*BLOCK (+ lost time after ``lost_at``)."""
    out = []
    for k in range(n_blocks):
        true = T0 + k * BLOCK_NS + (lost_blocks * BLOCK_NS if lost_at is not None and k >= lost_at else 0)
        obs = observe(k, true)
        lat = latest(k, true) if latest else None
        out += clock.push(true, k * N, N, int(obs), discontinuity=flag and k == lost_at, latest_ns=lat)
    out += clock.flush()
    truth = np.array([t for t, _ in out])
    stamps = np.array([s for _, s in out], dtype=np.int64)
    return truth, stamps


def test_index_to_ns_is_exact_over_a_day():
    clock = CaptureClock(FS)
    assert clock.offset_ns(FS * 86400) == 86400 * 10 ** 9
    assert clock.offset_ns(N) == 185_759_637  # 185759637.19 ns rounded
    assert CaptureClock(44100.0).offset_ns(441) == 10_000_000


def test_jittered_observations_give_exactly_spaced_stamps():
    rng = np.random.default_rng(0)
    clock = CaptureClock(FS, warmup=8)
    truth, stamps = _run(clock, 300, lambda k, t: t + rng.uniform(-0.04e9, 0.04e9))
    spacing = np.diff(stamps)
    assert np.all(np.abs(spacing - BLOCK_NS) <= 1.0)  # integer-ns rounding only
    assert abs(np.mean(stamps - truth)) < 0.02e9 and clock.steps == [] and clock.slew_total_ns == 0


def test_device_clock_drift_is_followed_by_bounded_slew():
    # the device runs 300 ppm fast relative to the node clock: observed times stretch by 1 - 300e-6
    rng = np.random.default_rng(1)
    clock = CaptureClock(FS, warmup=8, tolerance_s=0.02, max_slew_ppm=500, history=15)
    n = 3000  # ~9 minutes of packets
    truth, stamps = _run(clock, n, lambda k, t: T0 + (t - T0) * (1 - 300e-6) + rng.normal(0, 0.01e9))
    true_obs = T0 + (truth - T0) * (1 - 300e-6)
    err = (stamps - true_obs) / 1e9
    assert np.abs(err[-500:]).max() < 0.03  # held near the tolerance instead of drifting 0.17 s away
    spacing = np.diff(stamps)
    assert np.abs(spacing - BLOCK_NS).max() <= BLOCK_NS * 500e-6 + 1
    assert clock.slew_total_ns < 0 and clock.steps == []


@pytest.mark.parametrize('flag', [True, False])
def test_lost_samples_step_the_anchor(flag):
    rng = np.random.default_rng(2)
    clock = CaptureClock(FS, warmup=8, step_s=0.5, history=15)
    truth, stamps = _run(clock, 60, lambda k, t: t + rng.uniform(-0.02e9, 0.02e9), lost_at=30,
                         lost_blocks=3, flag=flag)
    assert len(clock.steps) == 1
    assert clock.steps[0].jump_ns == pytest.approx(3 * BLOCK_NS, abs=0.04e9)
    # without the device's flag the running median (15 blocks) notices the jump after 8 blocks
    settled = 30 if flag else 38
    assert np.abs(stamps[settled:] - truth[settled:]).max() < 0.05e9
    spacing = np.diff(stamps)
    assert np.all(np.abs(np.delete(spacing, np.arange(29, settled)) - BLOCK_NS) <= 1.0)


def test_end_of_block_adc_times_are_recognised_after_a_startup_backlog():
    # the host reports the time of the block's end; the first 3 blocks come in a burst from a backlog
    clock = CaptureClock(FS, warmup=8)

    def arrival(k, t):
        backlog = 0.3e9 if k < 3 else 0.003e9
        return t + BLOCK_NS + backlog

    truth, stamps = _run(clock, 40, lambda k, t: t + BLOCK_NS, latest=lambda k, t: arrival(k, t) - BLOCK_NS)
    assert clock.convention == 'end_of_block'
    assert np.abs(stamps - truth).max() < 1e6 and clock.causality_violations == 0


def test_first_sample_adc_times_are_left_alone():
    clock = CaptureClock(FS, warmup=8)
    truth, stamps = _run(clock, 40, lambda k, t: t, latest=lambda k, t: t + 0.01e9)
    assert clock.convention == 'first_sample' and clock.bias_ns == 0
    assert np.abs(stamps - truth).max() <= 1


def test_bad_arguments():
    with pytest.raises(ValueError):
        CaptureClock(0)
    with pytest.raises(ValueError):
        CaptureClock(FS, warmup=0)
    with pytest.raises(ValueError):
        CaptureClock(FS, tolerance_s=1.0, step_s=0.5)


def test_pulseaudio_like_wander_leaves_default_stamps_exact():
    # measured through PulseAudio's ALSA plug-in: the ADC times sit -0.12 s off for the first blocks, then
    # run away by up to +0.12 s over the 5 s a playback stream plays and snap back when it stops, with
    # single-block spikes; the samples themselves are continuous
    rng = np.random.default_rng(4)
    clock = CaptureClock(FS)
    wander = np.concatenate([np.full(7, -0.118), np.full(10, -0.004), np.linspace(0.02, 0.12, 27),
                             np.full(60, -0.002)]) * 1e9
    spikes = np.where(rng.uniform(size=len(wander)) < 0.08, rng.uniform(-0.2, 0.2, len(wander)) * 1e9, 0)
    truth, stamps = _run(clock, len(wander), lambda k, t: t + wander[k] + spikes[k] + rng.normal(0, 3e6))
    assert np.all(np.abs(np.diff(stamps) - BLOCK_NS) <= 1.0) and clock.slew_total_ns == 0
    assert clock.steps == [] and np.abs(stamps - truth).max() < 0.15e9
