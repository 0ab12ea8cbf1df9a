"""Scenarios: YAML files validated on load into frozen dataclasses.

A scenario names the vehicle and firmware, the room, the pose source, the position controller
and a mission: a take-off, then a list of segments, each holding a goal for a duration. A
segment marked ``record: hover`` is a hover window for the hover metrics; goal changes inside
``record: steps`` segments are scored as step responses (thesis sec. 5.2.1).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import yaml

from nanoflie.config import bounded, from_dict, set_path
from nanoflie.control.position import ThesisPidOptions
from nanoflie.control.predictive import PredictiveOptions
from nanoflie.errors import ScenarioError
from nanoflie.sim.crazyflie import VehicleOptions
from nanoflie.sim.mocap import MocapOptions
from nanoflie.sim.world import WorldOptions
from nanoflie.sources.kinect_options import KinectSourceOptions
from nanoflie.sources.vislam_options import VislamSourceOptions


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
    seed: int = 0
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
        return p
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
        raise ScenarioError(f"--set expects key.path=value, got {text!r}", key=text)
    key, raw = text.split("=", 1)
    try:
        value = yaml.safe_load(raw)
    except yaml.YAMLError as exc:
        raise ScenarioError(f"cannot parse value {raw!r}: {exc}", key=key) from exc
    return key.strip(), value


def load_scenario(name_or_path: str, overrides: list[str] | tuple[str, ...] = ()) -> Scenario:
    path = resolve_path(name_or_path)
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ScenarioError(f"invalid YAML: {exc}", file=str(path)) from exc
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
    if not scenario.mission.segments and not scenario.mission.until_battery_empty:
        raise ScenarioError("the mission has no segments", file=str(path), key="mission.segments")
    return scenario
