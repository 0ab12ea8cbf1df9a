"""The Crazyflie 2.1 flies on its own calibration (Förster 2015), not the thesis CF1's."""

import pytest

from nanoflie.flight.outputs import compute_metrics
from nanoflie.flight.sim import fly
from nanoflie.scenario import load_scenario

pytestmark = pytest.mark.flight

SHORT = [
    "mission.takeoff.settle_s=6",
    "mission.segments=[{goal: [0, 0, 1], duration_s: 15, record: hover}]",
]


def test_cf2_hovers_at_half_throttle_on_mocap():
    sc = load_scenario("hover_cf2_mocap", SHORT)
    assert sc.vehicle.model == "crazyflie21" and sc.vehicle.firmware == "cf2"
    m = compute_metrics(fly(sc, seed=0))
    assert m["stable"]
    v = m["vehicle"]
    # Förster's fit with 29 g: about 37,000 PWM; a real CF2.x hovers near 36,000 (50-60 %).
    assert 0.50 < v["hover_throttle_start"] < 0.60
    assert 0.50 < v["hover_throttle_end"] < 0.60
    assert m["hover"]["rmse_cm"]["xyz"] < 8.0
    assert m["hover"]["rmse_cm"]["z"] < 1.0
