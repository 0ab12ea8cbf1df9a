"""Closed-loop hover on the simulated ceiling Kinect (depth rendering, tracker, filter)."""

import numpy as np
import pytest

from nanoflie.flight import fly
from nanoflie.outputs import compute_metrics
from nanoflie.scenario import load_scenario
from nanoflie.sources import FlightObserver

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
    sc = load_scenario("hover_kinect", [*SHORT, f"pose_source.kinect.overlay.dir={tmp_path}",
                                        "pose_source.kinect.overlay.every=60"])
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
    assert d["filtered"]["rmse_cm"]["xyz"] < 2.5
    # the controller flew on the filtered poses; observers saw every tracked frame
    est = [e.source for e in r.log.estimates]
    assert set(est) == {"kinect_prior", "kinect_filtered"}
    assert events.frames == d["detection"]["frames"]
    assert events.shapes == {(480, 640), (480, 640, 3)}
    pngs = sorted(tmp_path.glob("kinect_*.png"))
    assert len(pngs) == d["overlays_saved"] == int(np.ceil(events.frames / 60))
