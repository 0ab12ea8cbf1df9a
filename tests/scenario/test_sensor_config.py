"""A malformed sensor block in a scenario fails on load with a message naming the key."""

from __future__ import annotations

import pytest

from nanoflie.commands.cli import main
from nanoflie.core.errors import ScenarioError
from nanoflie.scenario import load_scenario
from nanoflie.sim.sensors.options import BaroOptions

pytestmark = pytest.mark.system


@pytest.mark.parametrize(
    ("override", "key", "hint"),
    [
        ("vehicle.baro.osr=300", "vehicle.baro.osr", "256, 512, 1024, 2048, 4096"),
        ("vehicle.baro.reference.osr=8192", "vehicle.baro.reference.osr", "4096"),
        ("vehicle.baro.pressure_hz=500", "vehicle.baro.pressure_hz", "200"),
        ("vehicle.baro.weather.step_max_pa=-1", "vehicle.baro.weather.step_max_pa", "0.0 .."),
        ("vehicle.baro.osr_x=4096", "vehicle.baro.osr_x", "allowed:"),
        ("vehicle.baro.enabled=maybe", "vehicle.baro.enabled", "true or false"),
        ("vehicle.baro={pressure_hz: 190, temperature_hz: 100}", "vehicle.baro", "do not fit"),
    ],
)
def test_bad_baro_block_names_the_key(override: str, key: str, hint: str) -> None:
    with pytest.raises(ScenarioError) as info:
        load_scenario("hover_mocap", [override])
    assert info.value.key == key
    assert f"key '{key}'" in str(info.value) and hint in str(info.value)
    assert "hover_mocap.yaml" in str(info.value)


def test_good_baro_block_loads() -> None:
    sc = load_scenario("hover_mocap", ["vehicle.baro.osr=1024", "vehicle.baro.wash_pa=0"])
    assert sc.vehicle.baro == BaroOptions(osr=1024, wash_pa=0.0)


def test_snapshot_cli_exits_2_on_a_bad_sensor_block(tmp_path, capsys) -> None:
    assert main(["snapshot", "hover_mocap", "--out", str(tmp_path),
                 "--set", "vehicle.baro.osr=300"]) == 2
    assert "vehicle.baro.osr" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


def test_snapshot_cli_exits_2_on_an_unknown_corruption_kind(tmp_path, capsys) -> None:
    assert main(["snapshot", "hover_mocap", "--out", str(tmp_path), "--corruption", "fire"]) == 2
    err = capsys.readouterr().err
    assert "--corruption" in err and "row_shift" in err
