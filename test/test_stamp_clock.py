"""StampClock: the receive-to-stamp offset is the minimum over the last samples."""

import numpy as np

from fusion_poser_ros.runtime.stamp_clock import StampClock


def test_offset_is_the_windowed_minimum_of_receive_minus_stamp():
    rng = np.random.default_rng(3)
    clock = StampClock(window=50)
    offsets = []
    for i in range(1000):
        stamp = 100.0 + i / 60.0
        delay = 0.002 + rng.exponential(0.004)           # transport delay, never negative
        receive = stamp + 7.0 + delay                    # the receiver's clock is 7 s ahead
        clock.observe(receive, stamp)
        offsets.append(receive - stamp)
        want = min(offsets[-50:])                        # the brute-force definition
        assert clock.stamp_now(receive) == receive - want
    assert abs(clock.stamp_now(200.0) - (200.0 - 7.0)) < 0.003


def test_a_stamp_jump_starts_over_and_nothing_observed_is_none():
    clock = StampClock()
    assert clock.stamp_now(1.0) is None
    for i in range(10):
        clock.observe(50.0 + i * 0.01 + 0.001, i * 0.01)       # offset 50
    clock.observe(60.0, 0.0)                                   # a bag loop: offset 60
    assert abs(clock.stamp_now(61.0) - 1.0) < 1e-9
