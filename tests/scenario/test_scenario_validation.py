"""A scenario is validated whole on load: what loads also builds, and what cannot build is refused.

Every bundled scenario loads and its world and vehicle build (the pose source's additions to
the MJCF included); the rules that join several keys raise a ScenarioError naming the key, and
the CLI exits 2 on them instead of dying with a traceback when the vehicle is built.
"""

from __future__ import annotations

import nanoflie  # noqa: F401  (sets MUJOCO_GL=egl before mujoco is imported)

# isort: split

import mujoco
import pytest

from nanoflie.commands.cli import main
from nanoflie.core.errors import ScenarioError
from nanoflie.core.rng import RandomStreams
from nanoflie.flight.assemble import BARE_CF1_MASS_KG, build_vehicle, build_world, scenario_world
from nanoflie.pose_sources import source_factory
from nanoflie.scenario import WORLD_CAMERAS, list_scenarios, load_scenario
from nanoflie.sim.options import VehicleOptions, WorldOptions, allowed_physics_dts

pytestmark = pytest.mark.system


@pytest.mark.parametrize("name", list_scenarios())
def test_every_bundled_scenario_loads_and_builds(name: str) -> None:
    sc = load_scenario(name)
    kind = sc.pose_source.kind
    factory = source_factory(kind) if kind in ("kinect", "vislam") else None
    world = scenario_world(sc, factory)
    vehicle = build_vehicle(sc, world, RandomStreams.spawn(sc.seed))
    assert vehicle.dt == sc.world.physics_dt
    m = world.model
    cameras = {m.camera(i).name for i in range(m.ncam)}
    assert set(WORLD_CAMERAS) <= cameras
    if kind == "kinect":
        assert "kinect" in cameras
    if not sc.vehicle.payload:
        assert world.vehicle_mass == pytest.approx(BARE_CF1_MASS_KG)


def test_the_world_cameras_are_the_models_own() -> None:
    world = build_world(VehicleOptions(model="crazyflie21"), WorldOptions(room="office"))
    m = world.model
    assert sorted(m.camera(i).name for i in range(m.ncam)) == sorted(WORLD_CAMERAS)


def test_a_physics_step_that_breaks_the_rate_loop_exits_2(capsys) -> None:
    assert main(["fly", "hover_mocap", "--set", "world.physics_dt=0.003"]) == 2
    err = capsys.readouterr().err
    assert "world.physics_dt" in err and "0.001" in err and "Traceback" not in err


@pytest.mark.parametrize("dt", allowed_physics_dts(500.0))
def test_every_allowed_physics_step_builds_a_vehicle(dt: float) -> None:
    sc = load_scenario("hover_mocap", [f"world.physics_dt={dt!r}"])
    world = build_world(sc.vehicle, sc.world)
    vehicle = build_vehicle(sc.vehicle, world, RandomStreams.spawn(0))
    vehicle.step_until(0.1)
    assert mujoco.mj_name2id(world.model, mujoco.mjtObj.mjOBJ_BODY, "cf/base") >= 0
    assert vehicle.t == pytest.approx(0.1)


@pytest.mark.parametrize(
    ("name", "overrides", "key"),
    [
        ("hover_mocap", ["vehicle.telemetry.imu_hz=250"], "vehicle.telemetry.imu_hz"),
        ("hover_mocap", ["vehicle.model=crazyflie21", "vehicle.payload=false"], "vehicle.payload"),
        ("hover_mocap", ["world.room=office", "world.start_p=[3.0, 0.0, 0.0]"], "world.start_p"),
        (
            "hover_mocap",
            ["mission.segments=[{goal: [0, 0, 1]}, {goal: [4.5, 0, 1]}]"],
            "mission.segments[1].goal",
        ),
        (
            "hover_mocap",
            ["world.room=office", "mission.takeoff.height_m=3"],
            "mission.takeoff.height_m",
        ),
        (
            "hover_kinect",
            ["mission.takeoff.wait_calibration_s=0.5"],
            "mission.takeoff.wait_calibration_s",
        ),
        ("hover_vislam", ["pose_source.vislam.start_s=2.5"], "pose_source.vislam.start_s"),
        (
            "hover_vislam",
            ["pose_source.vislam.camera_name=cf/nose"],
            "pose_source.vislam.camera_name",
        ),
    ],
)
def test_a_cross_field_rule_names_its_key(name: str, overrides: list[str], key: str) -> None:
    with pytest.raises(ScenarioError) as info:
        load_scenario(name, overrides)
    assert info.value.key == key


def test_the_kinect_background_rule_passes_when_the_tracker_only_observes() -> None:
    sc = load_scenario("kinect_range", ["mission.takeoff.wait_calibration_s=0.5"])
    assert sc.pose_source.kinect.control == "truth"


def test_the_bare_vehicle_is_refused_on_a_model_without_a_payload() -> None:
    with pytest.raises(ScenarioError) as info:
        build_world(VehicleOptions(model="crazyflie21", payload=False), WorldOptions())
    assert info.value.key == "vehicle.payload"
