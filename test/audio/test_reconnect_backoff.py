# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Re-open waits: doubling up to the cap, back to the start after a success, bad settings refused."""

import pytest

from dynarray_ros.audio.reconnect_backoff import ReconnectBackoff


def test_waits_double_up_to_the_cap_and_reset_after_success():
    b = ReconnectBackoff(0.5, 3.0)
    assert [b.next_wait() for _ in range(5)] == [0.5, 1.0, 2.0, 3.0, 3.0]
    b.reset()
    assert b.next_wait() == 0.5


def test_bad_settings_are_refused():
    for initial, cap in ((0.0, 1.0), (2.0, 1.0)):
        with pytest.raises(ValueError, match='initial_s'):
            ReconnectBackoff(initial, cap)
