"""The host's pose-loss failsafe: level and hold thrust, hand back on a pose, land blind."""

import numpy as np
import pytest

from nanoflie.flight.outputs import compute_metrics
from nanoflie.flight.sim import fly
from nanoflie.scenario import load_scenario

pytestmark = pytest.mark.flight

BASE = [
    "mission.takeoff.settle_s=6",
    "mission.segments=[{goal: [0, 0, 1], duration_s: 14, record: hover}]",
]


def _fly(outage):
    sc = load_scenario("hover_mocap", [*BASE, f"pose_source.mocap.outages_s=[{outage}]"])
    r = fly(sc, seed=2)
    return r, compute_metrics(r)


def test_a_short_occlusion_is_held_level_and_control_comes_back():
    r, m = _fly("[12.0, 13.2]")
    assert m["stable"], m.get("failure")
    loss = m["pose_loss"]
    assert loss["episodes"] == 1 and not loss["landed_blind"]
    assert 1.2 <= loss["longest_s"] < 1.3  # from the last pose to the first one back
    assert r.source_diagnostics["occluded_samples"] == 120
    a = r.log.arrays()
    late = a["t"] > 18.0  # control back for 5 s: back over the goal
    assert np.max(np.linalg.norm(a["p_gt"][late] - [0, 0, 1], axis=1)) < 0.25


def test_a_lost_pose_stream_ends_in_a_blind_landing_not_a_flyaway():
    r, m = _fly("[12.0, 100.0]")
    assert not m["stable"]
    assert "pose lost at 11.99 s" in m["failure"] and "landed blind" in m["failure"]
    assert m["pose_loss"]["landed_blind"]
    a = r.log.arrays()
    after = a["t"] > 12.0
    p = a["p_gt"][after]
    assert p[-1, 2] < 0.1  # on the floor
    drift = np.linalg.norm(p[:, :2] - p[0, :2], axis=1)
    assert np.max(drift) < 1.0  # levelled: no flyaway in the last tilt direction
    q = a["q_gt"][after]
    up_z = 1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2)
    assert np.degrees(np.arccos(np.clip(up_z, -1, 1))).max() < 30.0
