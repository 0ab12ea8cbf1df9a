"""Closed-loop hover on the simulated ceiling Kinect (depth rendering, tracker, filter)."""

import numpy as np
import pytest

from nanoflie.flight.outputs import compute_metrics
from nanoflie.flight.sim import fly
from nanoflie.pose_sources.context import FlightObserver
from nanoflie.scenario import load_scenario

pytestmark = pytest.mark.flight

SHORT = [
    "mission.takeoff.settle_s=4",
    "mission.segments=[{goal: [0, 0, 1], duration_s: 8, record: hover}]",
    "pose_source.kinect.tracker.detector.surface_to_centre_m=0.016",
]


class _KinectEvents(FlightObserver):
    def __init__(self) -> None:
        self.frames = 0
        self.shapes: set[tuple[int, ...]] = set()

    def on_event(self, kind, t, payload):
        if kind == "kinect":
            self.frames += 1
            self.shapes.add(payload["depth"].shape)
            self.shapes.add(payload["overlay"].shape)


@pytest.mark.slow
def test_hover_on_the_kinect_filter(tmp_path):
    sc = load_scenario(
        "hover_kinect",
        [
            *SHORT,
            f"pose_source.kinect.overlay.dir={tmp_path}",
            "pose_source.kinect.overlay.every=60",
        ],
    )
    events = _KinectEvents()
    r = fly(sc, seed=1, observers=[events])
    m = compute_metrics(r)
    assert m["stable"], m.get("failure")
    assert m["hover"]["rmse_cm"]["xyz"] < 12.0  # thesis, Kinect: 7.2 over 60 s
    assert m["hover"]["rmse_cm"]["z"] < 3.0
    d = m["estimator"]["diagnostics"]
    # it took off on the start pose, then tracked on every visible frame
    assert 0 < d["prior_poses"] < 90
    assert d["predicted_poses"] > 600  # 100 Hz between the 30 Hz frames
    assert d["detection"]["rate"] >= 0.99
    assert d["detection"]["wrong"] == 0
    # both detectors ran on the same frames and stay within a few cm of the truth
    assert d["raw"]["valid"] > 300 and d["filtered"]["valid"] > 300
    assert d["raw"]["rmse_cm"]["xyz"] < 2.5
    # the filter's estimate at each capture time; its poses are predicted output_lead_s
    # (0.25 s) ahead, which the constant-velocity model misses by a little more
    assert d["filtered"]["track"]["rmse_cm"]["xyz"] < 2.5
    assert d["filtered"]["track"]["wrong"] == 0
    assert d["filtered"]["rmse_cm"]["xyz"] < 4.0
    # the controller flew on the filtered poses; observers saw every tracked frame
    est = [e.source for e in r.log.estimates]
    assert set(est) == {"kinect_prior", "kinect_filtered"}
    assert events.frames == d["detection"]["frames"]
    assert events.shapes == {(480, 640), (480, 640, 3)}
    pngs = sorted(tmp_path.glob("kinect_*.png"))
    assert len(pngs) == d["overlays_saved"] == int(np.ceil(events.frames / 60))


@pytest.mark.slow
def test_range_sweep_starts_clear_of_the_minimum_range():
    """kinect_range takes off 1 m from the table Kinect: every frame there is detected."""
    sc = load_scenario("kinect_range")
    m = compute_metrics(fly(sc, duration_s=13.0))  # take-off, 6 s at 1 m, the step to 1.5 m
    det = m["estimator"]["diagnostics"]["detection"]
    bins = {tuple(b["depth_m"]): b for b in det["by_depth"]}
    assert min(lo for lo, _ in bins) >= 0.8  # never inside the Kinect's 0.8 m minimum range
    assert sum(b["frames"] for b in bins.values()) > 100
    for b in bins.values():
        assert b["rate"] >= 0.99, b
        assert b["wrong"] == 0 and b["filtered_wrong"] == 0, b
    assert det["wrong"] == 0 and det["filtered_wrong"] == 0
