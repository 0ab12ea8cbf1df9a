"""The VI-SLAM scenarios load, and the flight source renders on schedule and bootstraps."""

from __future__ import annotations

import pytest

from nanoflie.core.errors import ScenarioError
from nanoflie.flight.sim import fly
from nanoflie.scenario import load_scenario

pytestmark = pytest.mark.system


@pytest.mark.parametrize("name", ["hover_vislam", "waypoints_vislam", "vislam_eval"])
def test_scenarios_load(name: str) -> None:
    sc = load_scenario(name)
    assert sc.pose_source.kind == "vislam"
    vo = sc.pose_source.vislam
    assert vo.control_from == ("mocap" if name == "vislam_eval" else "vislam")
    assert vo.slam.scale.method == "baro" and sc.vehicle.telemetry.baro_hz > 0
    assert vo.slam.init.min_wait_s > sc.mission.takeoff.ramp_s


def test_waypoints_are_three_square_circuits() -> None:
    goals = [s.goal for s in load_scenario("waypoints_vislam").mission.segments]
    assert len(goals) == 12 and goals[:4] == goals[4:8] == goals[8:]
    steps = {
        tuple(round(abs(a - b), 3) for a, b in zip(g0, g1, strict=True))
        for g0, g1 in zip(goals, goals[1:], strict=False)
    }
    assert steps == {(1.0, 0.0, 0.0), (0.0, 0.0, 0.5)}


def test_bad_option_names_the_key() -> None:
    with pytest.raises(ScenarioError, match="pose_source.vislam.slam.scale.method"):
        load_scenario("hover_vislam", ["pose_source.vislam.slam.scale.method=laser"])


def test_flight_source_renders_at_25_fps_and_bootstraps_on_mocap() -> None:
    sc = load_scenario("hover_vislam")
    duration = 3.0
    result = fly(sc, seed=0, duration_s=duration)
    d = result.source_diagnostics
    assert result.stable
    vo = sc.pose_source.vislam
    expected = (duration - vo.start_s - vo.camera.field_dt) * vo.camera.fps
    assert d["camera"]["rendered"] == pytest.approx(expected, abs=1.5)
    received = d["camera"]["rendered"] - d["camera"]["dropped_link"]
    assert received - 2 <= d["slam"]["frames"] <= received  # the last ones may be in transit
    assert d["slam"]["state"] == "init" and d["score"]["poses"] == 0
    # before the map exists, the hand (motion capture) gives the controller its poses
    assert len(result.log.estimates) > 200
    assert all(p.source != "vislam" for p in result.log.estimates)


def test_bad_prediction_option_names_the_key() -> None:
    with pytest.raises(ScenarioError, match="pose_source.vislam.predict.mode"):
        load_scenario("hover_vislam", ["pose_source.vislam.predict.mode=kalman"])
    with pytest.raises(ScenarioError, match="pose_source.vislam.predict.lead_s"):
        load_scenario("hover_vislam", ["pose_source.vislam.predict.lead_s=-0.1"])


def test_open_loop_evaluation_predicts_nothing() -> None:
    assert load_scenario("vislam_eval").pose_source.vislam.predict.mode == "off"


def test_controller_gets_predictions_and_the_scored_poses_stay_the_slams() -> None:
    """After the SLAM initialises, the controller flies on predicted poses at 100 Hz, each
    ``lead_s`` past its delivery time; the scored poses are the SLAM's own, unchanged."""
    sc = load_scenario(
        "hover_vislam",
        [
            "pose_source.vislam.predict.mode=imu",
            "pose_source.vislam.predict.lead_s=0.24",
            "pose_source.vislam.predict.output_hz=100",
        ],
    )
    result = fly(sc, seed=0, duration_s=9.0)
    assert result.stable
    scored = result.scored_estimates
    assert scored and all(p.source == "vislam" for p in scored)
    # a scored pose is the SLAM's at its capture time, handed on after the pipeline's lag
    lag = [p.t_receive - p.t for p in scored]
    assert 0.02 < min(lag) and max(lag) < 0.12
    pred = [p for p in result.log.estimates if p.source == "vislam_predicted"]
    assert len(pred) > 50 and not any(p.source == "vislam" for p in result.log.estimates)
    assert all(p.t - p.t_receive == pytest.approx(0.24) for p in pred)
    dt = [b.t_receive - a.t_receive for a, b in zip(pred, pred[1:], strict=False)]
    assert max(dt) == pytest.approx(0.01, abs=2e-3)
    assert pred[0].t_receive >= scored[0].t_receive - 1e-9
