"""Frame numbers of a hardware video stream, and the VI-SLAM worker of wall-clock flights."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nanoflie.core.messages import Attitude, CameraFrame, PoseEstimate
from nanoflie.hardware.stream_readers import FrameCounter
from nanoflie.pose_sources.vislam_worker import SlamWorker

pytestmark = pytest.mark.unit

PERIOD = 0.04


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    drop=st.floats(0.0, 0.5),
    late_s=st.floats(0.0, 0.025),
    t0=st.floats(0.0, 1e4),
)
def test_lost_frames_are_counted_under_late_jitter(seed, drop, late_s, t0):
    """Frames lost upstream keep their numbers; arrivals up to 25 ms late do not add one.

    Frame 0 arrives on its slot: the counter's phase starts at the first arrival, and a
    first arrival late by L leaves an on-time frame after a gap L early, which no rounding
    can tell from a frame one slot later once 2 x 25 ms of spread exceed the 40 ms period
    (``FrameCounter``'s docstring). A first frame late by up to 10 ms is covered below."""
    rng = np.random.default_rng(seed)
    counter = FrameCounter(PERIOD)
    kept = [0] + [k for k in range(1, 300) if rng.random() >= drop]
    t_rx = [t0 + 0.021 + k * PERIOD + (rng.uniform(0.0, late_s) if k else 0.0) for k in kept]
    numbers = [counter.number(t) for t in t_rx]
    assert numbers == kept
    assert counter.missed == kept[-1] + 1 - len(kept)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), first_late_s=st.floats(0.0, 0.0099))
def test_a_late_first_frame_is_absorbed_within_a_quarter_period(seed, first_late_s):
    """A first arrival late by under a quarter period (the early window, ``1 - late_frac``)
    still numbers an on-time frame after a gap right, and the phase moves to it."""
    rng = np.random.default_rng(seed)
    counter = FrameCounter(PERIOD)
    kept = [0] + [k for k in range(1, 200) if rng.random() >= 0.3]
    t_rx = [first_late_s if k == 0 else k * PERIOD + rng.uniform(0.0, 0.02) for k in kept]
    assert [counter.number(t) for t in t_rx] == kept


def test_a_burst_after_a_stall_shifts_the_numbers_by_a_constant():
    """A reader that stalled gets the queued frames at once. The first of them cannot be told
    from a frame after lost ones; the rest, and the frames after, count on by one, so the
    numbers keep a constant offset from the camera's (which the SLAM's timestamp filter,
    fitting ``t_receive = seq * period + offset``, absorbs)."""
    counter = FrameCounter(PERIOD)
    t = [0.0, 0.04, 0.08, 0.2, 0.2005, 0.201, 0.24, 0.28, 0.32]  # frames 3-5 held to 0.2 s
    n = [counter.number(x) for x in t]
    assert n[:3] == [0, 1, 2] and np.all(np.diff(n[3:]) == 1)
    assert len({round(k * PERIOD - x, 6) for k, x in zip(n[6:], t[6:], strict=True)}) == 1


class FakeSlam:
    """Records what it is fed, in order; a frame takes ``frame_s`` of wall time."""

    def __init__(self, frame_s: float = 0.0):
        self.frame_s = frame_s
        self.fed: list[object] = []
        self.state = "init"
        self.counts = {"corrupt": 0, "relocalisations": 0}
        self.velocity_W = np.zeros(3)
        self.R_StoW = np.eye(3)
        self.stats = []
        self.last_features = None
        self.started = threading.Event()

    def feed(self, messages):
        self.fed.extend(messages)

    def feed_baro(self, msg, reference=False):
        self.fed.append(("ref", msg))

    def feed_frame(self, frame: CameraFrame):
        self.started.set()
        time.sleep(self.frame_s)
        self.fed.append(frame.seq)
        self.state = "tracking"
        self.stats.append(frame.seq)
        return [PoseEstimate(frame.t_capture, np.zeros(3), np.array([1.0, 0, 0, 0]), "x", True)]


def _frame(k: int) -> CameraFrame:
    return CameraFrame(k * PERIOD, k * PERIOD + 0.02, np.zeros((2, 2), np.uint8), True, k)


def _results(worker: SlamWorker, n: int, timeout_s: float = 5.0) -> list:
    out, deadline = [], time.monotonic() + timeout_s
    while len(out) < n and time.monotonic() < deadline:
        out.extend(worker.results())
        time.sleep(0.001)
    return out


def test_the_worker_keeps_the_order_and_skips_the_oldest_waiting_frame():
    slam = FakeSlam(frame_s=0.05)
    clock = iter(np.arange(100.0, 200.0, 0.5))
    worker = SlamWorker(slam, lambda: float(next(clock)), time.perf_counter, max_pending=1)
    try:
        att = Attitude(0.0, np.array([1.0, 0, 0, 0]), 0.0, 0.0, 0.0)
        worker.submit(_frame(0))
        assert slam.started.wait(2.0)  # frame 0 in hand: 1 and 2 wait, 1 is skipped
        worker.feed([att])
        worker.submit(_frame(1))
        worker.submit(_frame(2))
        res = _results(worker, 2)
    finally:
        worker.close()
    assert [r.frame.seq for r in res] == [0, 2] and worker.dropped == 1
    assert slam.fed == [0, att, 2]  # the telemetry is never skipped, and comes in order
    assert res[0].t_ready < res[1].t_ready and res[1].state == "tracking"
    assert worker.state == "tracking" and res[1].stats == 2


def test_a_frame_is_processed_with_the_telemetry_that_arrived_while_it_waited():
    slam = FakeSlam(frame_s=0.05)
    worker = SlamWorker(slam, time.monotonic, time.perf_counter, max_pending=1)
    try:
        att = [Attitude(0.01 * k, np.array([1.0, 0, 0, 0]), 0.0, 0.0, 0.0) for k in range(3)]
        worker.submit(_frame(0))
        assert slam.started.wait(2.0)
        worker.feed(att[:1])
        worker.submit(_frame(1))
        worker.feed(att[1:])  # after frame 1, before the worker takes it
        _results(worker, 2)
    finally:
        worker.close()
    assert slam.fed == [0, *att, 1]
