"""Scenarios: YAML files validated on load into frozen dataclasses.

A scenario names the vehicle and firmware, the room, the pose source, the position controller
and a mission: a take-off, then a list of segments, each holding a goal for a duration. A
segment marked ``record: hover`` is a hover window for the hover metrics; goal changes inside
``record: steps`` segments are scored as step responses (thesis sec. 5.2.1).
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Literal

from nanoflie.control.options import PredictiveOptions, ThesisPidOptions
from nanoflie.core.config import bounded, from_dict, load_yaml, read_yaml_file, set_path, short_repr
from nanoflie.core.errors import ScenarioError
from nanoflie.scenario.kinect_source import KinectSourceOptions
from nanoflie.scenario.vislam_source import VislamSourceOptions
from nanoflie.sim.options import MocapOptions, VehicleOptions, WorldOptions, check_physics_dt


@dataclass(frozen=True)
class PoseSourceOptions:
    kind: Literal["mocap", "truth", "kinect", "vislam"] = "mocap"
    mocap: MocapOptions = field(default_factory=MocapOptions)
    kinect: KinectSourceOptions = field(default_factory=KinectSourceOptions)
    vislam: VislamSourceOptions = field(default_factory=VislamSourceOptions)


@dataclass(frozen=True)
class ControllerOptions:
    kind: Literal["thesis_pid", "predictive"] = "thesis_pid"
    thesis_pid: ThesisPidOptions = field(default_factory=ThesisPidOptions)
    predictive: PredictiveOptions = field(default_factory=PredictiveOptions)
    setpoint_hz: float = bounded(100.0, 1.0, 1000.0, "cflib setpoint stream rate")
    pose_timeout_s: float = bounded(
        0.5, 0.05, 10.0, "no valid pose this long in flight: level, hold thrust (failsafe)"
    )
    failsafe_hold_s: float = bounded(2.0, 0.0, 60.0, "wait this long for poses, then land blind")
    failsafe_descent_pwm_s: float = bounded(
        1000.0, 100.0, 60000.0, "thrust taken off per second while landing blind"
    )


@dataclass(frozen=True)
class Segment:
    goal: tuple[float, float, float]
    duration_s: float = bounded(5.0, 0.0, 3600.0)
    yaw_deg: float = bounded(0.0, -180.0, 180.0)
    record: Literal["none", "hover", "steps"] = "none"


@dataclass(frozen=True)
class Takeoff:
    height_m: float = bounded(1.0, 0.05, 5.0)
    ramp_s: float = bounded(2.0, 0.0, 30.0)
    settle_s: float = bounded(8.0, 0.0, 600.0)
    wait_calibration_s: float = bounded(0.5, 0.0, 10.0)


@dataclass(frozen=True)
class Mission:
    takeoff: Takeoff = field(default_factory=Takeoff)
    segments: tuple[Segment, ...] = field(default_factory=tuple)
    until_battery_empty: bool = False


@dataclass(frozen=True)
class StabilityOptions:
    max_error_m: float = bounded(2.0, 0.1, 100.0, "distance from the goal that counts as diverged")
    max_tilt_deg: float = bounded(75.0, 5.0, 180.0)


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str = ""
    seed: int = bounded(0, 0, doc="random seed (non-negative)")
    vehicle: VehicleOptions = field(default_factory=VehicleOptions)
    world: WorldOptions = field(default_factory=WorldOptions)
    pose_source: PoseSourceOptions = field(default_factory=PoseSourceOptions)
    controller: ControllerOptions = field(default_factory=ControllerOptions)
    mission: Mission = field(default_factory=Mission)
    stability: StabilityOptions = field(default_factory=StabilityOptions)

    @property
    def duration_s(self) -> float:
        t = self.mission.takeoff
        return (
            t.wait_calibration_s
            + t.ramp_s
            + t.settle_s
            + sum(s.duration_s for s in self.mission.segments)
        )


def scenario_dir() -> Path:
    return Path(str(resources.files("nanoflie.scenarios")))


def list_scenarios() -> list[str]:
    return sorted(p.stem for p in scenario_dir().glob("*.yaml") if not p.stem.startswith("sweep"))


def resolve_path(name_or_path: str) -> Path:
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") and p.exists():
        return p  # a directory or an unreadable file is named when it is read
    candidate = scenario_dir() / f"{p.stem if p.suffix else name_or_path}.yaml"
    if candidate.exists():
        return candidate
    raise ScenarioError(
        f"no such scenario; allowed: a YAML path or one of {', '.join(list_scenarios())}",
        file=name_or_path,
    )


def parse_override(text: str) -> tuple[str, Any]:
    """``key.path=value`` with the value parsed as YAML (numbers, lists, booleans)."""
    if "=" not in text:
        raise ScenarioError(f"--set expects key.path=value, got {short_repr(text)}", key=text[:80])
    key, raw = text.split("=", 1)
    try:
        value = load_yaml(raw)
    except ScenarioError as exc:
        raise ScenarioError(f"cannot parse value {short_repr(raw)}: {exc}", key=key) from exc
    return key.strip(), value


def load_scenario(name_or_path: str, overrides: list[str] | tuple[str, ...] = ()) -> Scenario:
    path = resolve_path(name_or_path)
    raw = read_yaml_file(path, "scenario file")
    if not isinstance(raw, dict):
        raise ScenarioError("a scenario must be a mapping", file=str(path))
    raw = copy.deepcopy(raw)
    for text in overrides:
        key, value = parse_override(text)
        try:
            set_path(raw, key, value)
        except ScenarioError as exc:
            raise ScenarioError(str(exc), file=str(path), key=key) from exc
    raw.setdefault("name", path.stem)
    scenario = from_dict(Scenario, raw, file=str(path))
    return validate(scenario, file=str(path))


# -- the rules that join several keys ------------------------------------------------------------
#
# Each key is checked against its own bounds as it loads; these rules need more than one key
# (or the models and the firmware profile), and would otherwise fail only when the world, the
# vehicle or the pose source is built, with a traceback instead of the key to change.

TELEMETRY_TICK_S = 0.01  # SimCrazyflie sends telemetry from its 100 Hz aero tick
# The cameras of every compiled world (nanoflie.models): the onboard PAL camera and two views.
WORLD_CAMERAS = ("cf/pal", "chase", "overview")
PAYLOAD_MODELS = ("crazyflie1_camera",)  # the models whose camera payload can come off


def validate(sc: Scenario, file: str | None = None) -> Scenario:
    """Check the cross-field rules of ``sc``; returns it, or raises :class:`ScenarioError`."""
    for rule in (
        _name_is_a_folder_name,
        _mission_has_segments,
        _outages_in_order,
        _physics_dt_divides_rate_loop,
        _telemetry_fits_its_tick,
        _payload_fits_the_model,
        _mission_inside_the_room,
        _kinect_background_before_takeoff,
        _vislam_camera,
    ):
        rule(sc, file)
    return sc


MAX_NAME = 100  # characters of a scenario name (it names the run folder)


def _name_is_a_folder_name(sc: Scenario, file: str | None) -> None:
    """The name becomes ``runs/<name>-<seed>/``: no path separators, no leading dot."""
    name = sc.name
    bad = (
        not name
        or len(name) > MAX_NAME
        or name.startswith(".")
        or any(c in name for c in "/\\")
        or any(ord(c) < 32 or ord(c) == 127 for c in name)
    )
    if bad:
        raise ScenarioError(
            f"{short_repr(name)} cannot name a run folder; allowed: 1 .. {MAX_NAME} characters, "
            "no '/', '\\' or control characters, not starting with '.'",
            file=file,
            key="name",
        )


def _outages_in_order(sc: Scenario, file: str | None) -> None:
    for i, (t0, t1) in enumerate(sc.pose_source.mocap.outages_s):
        if not 0.0 <= t0 < t1:
            raise ScenarioError(
                f"outage [{t0:g}, {t1:g}) is empty or reversed; allowed: [t0, t1) with "
                "0 <= t0 < t1 (seconds of flight time)",
                file=file,
                key=f"pose_source.mocap.outages_s[{i}]",
            )


def _mission_has_segments(sc: Scenario, file: str | None) -> None:
    if not sc.mission.segments and not sc.mission.until_battery_empty:
        raise ScenarioError(
            "the mission has no segments (or set mission.until_battery_empty)",
            file=file,
            key="mission.segments",
        )


def _physics_dt_divides_rate_loop(sc: Scenario, file: str | None) -> None:
    try:
        check_physics_dt(sc.world.physics_dt, sc.vehicle.firmware)
    except ValueError as exc:
        raise ScenarioError(str(exc), file=file, key="world.physics_dt") from exc


def _telemetry_fits_its_tick(sc: Scenario, file: str | None) -> None:
    dt = sc.world.physics_dt
    tick_hz = 1.0 / (max(1, round(TELEMETRY_TICK_S / dt)) * dt)
    for f in dataclasses.fields(sc.vehicle.telemetry):
        hz = getattr(sc.vehicle.telemetry, f.name)
        if hz > tick_hz * (1.0 + 1e-6):
            raise ScenarioError(
                f"{hz:g} Hz is faster than the {tick_hz:g} Hz tick the vehicle sends telemetry "
                f"from; allowed: 0 (off) .. {tick_hz:g}",
                file=file,
                key=f"vehicle.telemetry.{f.name}",
            )


def _payload_fits_the_model(sc: Scenario, file: str | None) -> None:
    if not sc.vehicle.payload and sc.vehicle.model not in PAYLOAD_MODELS:
        raise ScenarioError(
            f"payload: false takes the camera off {', '.join(PAYLOAD_MODELS)} only, not "
            f"{sc.vehicle.model}; allowed: payload: true, or vehicle.model: crazyflie1_camera",
            file=file,
            key="vehicle.payload",
        )


def _mission_inside_the_room(sc: Scenario, file: str | None) -> None:
    from nanoflie.models.rooms import room_bounds

    lo, hi = (tuple(float(v) for v in b) for b in room_bounds(sc.world.room))
    space = (
        f"the flight space of room {sc.world.room}: x {lo[0]:g} .. {hi[0]:g}, "
        f"y {lo[1]:g} .. {hi[1]:g}, z {lo[2]:g} .. {hi[2]:g} m"
    )

    def inside(p) -> bool:
        return all(a <= x <= b for a, x, b in zip(lo, p, hi, strict=True))

    if not inside(sc.world.start_p):
        raise ScenarioError(
            f"start {sc.world.start_p} is outside {space}", file=file, key="world.start_p"
        )
    if sc.mission.takeoff.height_m > hi[2]:
        raise ScenarioError(
            f"{sc.mission.takeoff.height_m:g} m is above {space}",
            file=file,
            key="mission.takeoff.height_m",
        )
    for i, seg in enumerate(sc.mission.segments):
        if not inside(seg.goal):
            raise ScenarioError(
                f"goal {seg.goal} is outside {space}", file=file, key=f"mission.segments[{i}].goal"
            )


def _kinect_background_before_takeoff(sc: Scenario, file: str | None) -> None:
    o = sc.pose_source.kinect
    if sc.pose_source.kind != "kinect" or o.control == "truth":
        return
    n = o.tracker.background.n_frames
    t_bg = n / o.rate_hz
    t_off = sc.mission.takeoff.wait_calibration_s
    if t_bg > t_off + 1e-9:
        raise ScenarioError(
            f"the Kinect background takes {t_bg:.2f} s ({n} frames at {o.rate_hz:g} Hz) but the "
            f"take-off starts at {t_off:g} s; allowed: at least {t_bg:.2f} s, or fewer "
            "pose_source.kinect.tracker.background.n_frames",
            file=file,
            key="mission.takeoff.wait_calibration_s",
        )


def _vislam_camera(sc: Scenario, file: str | None) -> None:
    if sc.pose_source.kind != "vislam":
        return
    vo = sc.pose_source.vislam
    if vo.camera_name not in WORLD_CAMERAS:
        raise ScenarioError(
            f"no camera {short_repr(vo.camera_name)} in the world; allowed: "
            f"{', '.join(WORLD_CAMERAS)}",
            file=file,
            key="pose_source.vislam.camera_name",
        )
    t_first = vo.start_s + vo.camera.field_dt
    t_off = sc.mission.takeoff.wait_calibration_s
    if vo.anchor_to_start and t_first > t_off + 1e-9:
        raise ScenarioError(
            f"the first frame is captured at {t_first:g} s, after the take-off starts at "
            f"{t_off:g} s, so its keyframe is not at the start pose; allowed: at most "
            f"{t_off - vo.camera.field_dt:g} s, or mission.takeoff.wait_calibration_s later",
            file=file,
            key="pose_source.vislam.start_s",
        )
    if vo.camera.camera_file:
        from nanoflie.core.geometry.camera_models import FovCamera
        from nanoflie.core.geometry.camera_yaml import load_camera_yaml

        if not isinstance(load_camera_yaml(vo.camera.camera_file), FovCamera):
            raise ScenarioError(
                "the PAL camera file must hold a FOV model (model: fov)",
                file=vo.camera.camera_file,
                key="pose_source.vislam.camera.camera_file",
            )
