"""Clock sync (thesis sec. 6.4): known offsets and delays are recovered."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nanoflie.hardware.clocksync import (
    STAMP_MODULUS_MS,
    ClockSync,
    ClockSyncOptions,
    SlidingMinimum,
    StampUnwrapper,
)

pytestmark = pytest.mark.unit


@settings(max_examples=40, deadline=None)
@given(
    offset=st.floats(-1e4, 1e4),
    base_delay=st.floats(0.001, 0.02),
    jitter=st.floats(0.0, 0.005),
    seed=st.integers(0, 2**32 - 1),
)
def test_recovers_offset_with_symmetric_delays(offset, base_delay, jitter, seed):
    """Device time d, host time d + offset; one-way delays base + |jitter noise|."""
    rng = np.random.default_rng(seed)
    sync = ClockSync()
    for k in range(200):
        host = 100.0 + 0.01 * k
        up, down = base_delay + jitter * np.abs(rng.standard_normal(2))
        sync.add_ping(host, host + up + down)
        device_ms = int(round((host - offset) * 1000.0)) % STAMP_MODULUS_MS
        sync.add_stamp(device_ms, (device_ms / 1000.0 + offset) + base_delay
                       + jitter * abs(rng.standard_normal()))
    est = sync.estimate()
    # the minima converge to the base delay; the round trip of two half-normal jitters
    # over 200 pings keeps a small excess (about 0.1-0.2 jitter)
    assert est.one_way_s == pytest.approx(base_delay, abs=jitter * 0.35 + 1e-6)
    assert est.offset_s == pytest.approx(offset, abs=jitter * 0.35 + 1e-6)


def test_host_time_of_a_sample_is_its_true_time():
    sync = ClockSync()
    offset, d = 50.0, 0.004
    for k in range(50):
        t = 1.0 + 0.01 * k
        sync.add_ping(t + offset, t + offset + 2 * d)
        sync.add_stamp(int(round(t * 1000)), t + offset + d)
    assert sync.host_time(2.0) == pytest.approx(2.0 + offset, abs=1e-9)
    assert sync.stamp(3000, 3.0 + offset + 0.010) == pytest.approx(3.0 + offset, abs=1e-9)


def test_without_stamps_the_offset_is_unknown():
    with pytest.raises(ValueError, match="offset is unknown"):
        ClockSync().host_time(1.0)


def test_unwrapper_crosses_the_24_bit_wrap_and_tolerates_a_late_packet():
    u = StampUnwrapper()
    top = STAMP_MODULUS_MS - 5
    assert u(top) == top
    assert u(3) == STAMP_MODULUS_MS + 3
    assert u(top + 1) == top + 1  # late packet from before the wrap
    assert u(10) == STAMP_MODULUS_MS + 10


@given(st.lists(st.tuples(st.floats(0.0, 0.5), st.floats(-1e3, 1e3)), min_size=1, max_size=60),
       st.floats(0.05, 5.0))
def test_sliding_minimum_matches_brute_force(steps, window):
    sm = SlidingMinimum(window)
    t = 0.0
    seen: list[tuple[float, float]] = []
    for dt, v in steps:
        t += dt
        sm.add(t, v)
        seen.append((t, v))
        assert sm.value == min(x for tt, x in seen if tt >= t - window)


def test_window_forgets_an_old_fast_packet():
    sync = ClockSync(ClockSyncOptions(window_s=1.0))
    sync.add_ping(0.0, 0.001)
    for k in range(1, 30):
        sync.add_ping(0.1 * k, 0.1 * k + 0.010)
    assert sync.estimate().rtt_s == pytest.approx(0.010)
