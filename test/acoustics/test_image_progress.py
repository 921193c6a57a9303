# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""acoustics.image_progress: packets wait for the images up to their stamp, promises held until kept."""

from dynarray_ros.acoustics.image_progress import ImageProgress

WAIT = 2.0


def test_progress_without_promise_applies_at_once():
    p = ImageProgress()
    assert not p.covers(1.0) and p.alive(now=0.5, arrival=0.0, mic_wait=WAIT)
    assert p.on_progress(1.0, 1_000_000_000, False, now=10.0, mic_wait=WAIT) == []
    assert p.covers(1.0) and not p.covers(1.1)
    assert p.alive(11.9, arrival=0.0, mic_wait=WAIT) and not p.alive(12.0, arrival=0.0, mic_wait=WAIT)


def test_a_promise_holds_later_progress_until_the_microphones_arrive():
    p = ImageProgress()
    p.on_progress(1.0, 1_000_000_000, True, now=10.0, mic_wait=WAIT)
    p.on_progress(2.0, 2_000_000_000, False, now=10.1, mic_wait=WAIT)
    assert not p.covers(1.0)                   # held, and the next with it
    assert p.on_microphones([1_000_000_000], now=10.2, mic_wait=WAIT) == []
    assert p.covers(2.0)


def test_a_promise_not_kept_is_released_after_mic_wait_and_reported():
    p = ImageProgress()
    p.on_progress(1.0, 1_000_000_000, True, now=10.0, mic_wait=WAIT)
    assert p.apply(now=11.9, mic_wait=WAIT) == [] and not p.covers(1.0)
    missed = p.apply(now=12.0, mic_wait=WAIT)
    assert [n.stamp for n in missed] == [1.0] and p.covers(1.0)
    # microphones that came before their progress keep the promise at once
    p.on_microphones([3_000_000_000], now=12.1, mic_wait=WAIT)
    assert p.on_progress(3.0, 3_000_000_000, True, now=12.2, mic_wait=WAIT) == [] and p.covers(3.0)


def test_a_missed_promise_says_which_progress_and_the_wait():
    p = ImageProgress()
    p.on_progress(1.5, 1_500_000_000, True, now=10.0, mic_wait=WAIT)
    (note,) = p.apply(now=10.0 + WAIT, mic_wait=WAIT)
    assert note.missed_message(WAIT) == (f'microphones_progress at 1.500000 s promised microphones that did '
                                         f'not arrive within mic_wait ({WAIT} s); going on without them')


def test_a_far_future_progress_is_refused_and_a_looped_replay_re_anchors_backwards():
    p = ImageProgress(jump_s=5.0, confirm=3)
    for k in range(5):
        p.on_progress(100.0 + k, int((100 + k) * 1e9), False, now=10.0 + k, mic_wait=WAIT)
    p.on_progress(1e9, 10 ** 18, False, now=15.0, mic_wait=WAIT)
    assert p.progress == 104.0 and not p.covers(200.0)        # one absurd stamp covers nothing
    assert p.take_reports()[0][0] == 'image progress time jumps' and p.take_reports() == []
    for k in range(3):  # the replay loops back by 100 s
        p.on_progress(4.0 + k, int((4 + k) * 1e9), False, now=16.0 + k, mic_wait=WAIT)
    assert p.progress == 6.0 and not p.covers(50.0)
    keys = [key for key, _ in p.take_reports()]
    assert keys == ['image progress time jumps'] * 2 + ['image progress re-anchors']


def test_the_gate_times_out_on_a_stream_that_cannot_catch_up_and_resumes_when_it_does():
    p = ImageProgress()
    p.on_progress(100.0, 100_000_000_000, False, now=0.0, mic_wait=WAIT)
    # the camera clock is 3 s behind the audio: progress keeps coming but never reaches the packets
    assert p.gate(103.0, now=1.0, arrival=0.5, waiting_since=0.5, mic_wait=WAIT, timeout=5.0) == 'wait'
    p.on_progress(100.5, 100_500_000_000, False, now=5.0, mic_wait=WAIT)
    assert p.gate(103.0, now=5.6, arrival=0.5, waiting_since=0.5, mic_wait=WAIT, timeout=5.0) == 'timeout'
    assert 'did not reach the packet stamp 103.000000 s' in p.timeout_message(103.0, 5.0)
    # after the timeout packets go at once while the progress is behind them
    assert p.gate(103.2, now=5.7, arrival=5.6, waiting_since=5.7, mic_wait=WAIT, timeout=5.0) == 'go'
    p.on_progress(104.0, 104_000_000_000, False, now=5.8, mic_wait=WAIT)
    assert p.gate(103.4, now=5.8, arrival=5.7, waiting_since=5.8, mic_wait=WAIT, timeout=5.0) == 'go'
    assert not p.bypassing                                     # caught up: the next packet waits again
    assert p.gate(104.5, now=5.9, arrival=5.8, waiting_since=5.9, mic_wait=WAIT, timeout=5.0) == 'wait'


def test_the_clock_offset_is_the_newest_audio_minus_the_progress():
    p = ImageProgress(jump_s=5.0)
    assert p.clock_offset() != p.clock_offset()                # nan before both are known
    p.on_progress(100.0, 100_000_000_000, False, now=0.0, mic_wait=WAIT)
    p.note_audio(103.0)
    p.note_audio(102.0)
    assert p.clock_offset() == 3.0
    p.note_audio(10.0)                                         # the audio looped back: followed
    assert p.clock_offset() == -90.0
