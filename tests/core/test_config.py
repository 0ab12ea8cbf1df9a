"""Configuration loading errors name the file, the key and what is allowed."""

import pytest

from nanoflie.core.config import from_dict
from nanoflie.core.errors import ScenarioError
from nanoflie.scenario import Scenario, load_scenario

pytestmark = pytest.mark.unit


def test_unknown_key_is_named_with_allowed_keys():
    with pytest.raises(ScenarioError) as e:
        from_dict(Scenario, {"name": "x", "vehicle": {"modle": "crazyflie21"}}, file="f.yaml")
    msg = str(e.value)
    assert "f.yaml" in msg and "vehicle.modle" in msg and "allowed" in msg and "model" in msg


def test_bad_literal_lists_the_choices():
    with pytest.raises(ScenarioError) as e:
        from_dict(Scenario, {"name": "x", "vehicle": {"firmware": "cf3"}}, file="f.yaml")
    assert "vehicle.firmware" in str(e.value) and "'cf1_2014'" in str(e.value)


def test_out_of_range_and_wrong_type():
    with pytest.raises(ScenarioError, match=r"pose_source\.mocap\.rate_hz.*out of range"):
        from_dict(Scenario, {"name": "x", "pose_source": {"mocap": {"rate_hz": 0}}})
    with pytest.raises(ScenarioError, match=r"mission\.segments\[0\]\.goal"):
        from_dict(Scenario, {"name": "x", "mission": {"segments": [{"goal": [0, 1]}]}})
    with pytest.raises(ScenarioError, match="expected true or false"):
        from_dict(Scenario, {"name": "x", "vehicle": {"payload": "yes"}})


def test_overrides_are_validated():
    with pytest.raises(ScenarioError, match="controller.thesis_pid.kp_xyz"):
        load_scenario("hover_mocap", ["controller.thesis_pid.kp_xyz=3"])
    sc = load_scenario("hover_mocap", ["pose_source.mocap.lag_s=0.05"])
    assert sc.pose_source.mocap.lag_s == 0.05


def test_every_bundled_scenario_loads():
    from nanoflie.scenario import list_scenarios

    names = list_scenarios()
    assert {"hover_mocap", "hover_mocap_lag75", "hover_mocap_lag100", "waypoints_mocap"} <= set(
        names
    )
    for name in names:
        assert load_scenario(name).name == name
