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
