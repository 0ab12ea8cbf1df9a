"""The cf2 ports against the firmware's own C (reference vectors in tests/data/firmware).

The vectors were written by tools/firmware_vectors.py from the firmware's SWIG bindings
(see docs/firmware.md); here the Python ports run on the same inputs. Integer outputs
(motor and attitude counts) may differ by 1 count, floats by 1e-4 (plus 1e-6 relative).
"""

from __future__ import annotations

import json
import math
import struct
from functools import cache
from pathlib import Path

import pytest

from nanoflie.firmware.cf2 import power
from nanoflie.firmware.cf2.attitude import AttitudeController
from nanoflie.firmware.cf2.controller import ControllerPid
from nanoflie.firmware.cf2.filters import F
from nanoflie.firmware.cf2.pid import Pid
from nanoflie.firmware.cf2.planner import Planner, trajectory_from_memory
from nanoflie.firmware.cf2.position import PositionController
from nanoflie.firmware.cf2.pptraj import POLY4D_SIZE, is_traj_eval_valid
from nanoflie.firmware.cf2.types import (
    Attitude,
    Control,
    SensorData,
    Setpoint,
    StabMode,
    State,
    TrajPoint,
    Vec3,
)

pytestmark = pytest.mark.unit

DATA = Path(__file__).resolve().parents[1] / "data" / "firmware"
MODE_AXES = ("x", "y", "z", "roll", "pitch", "yaw", "quat")
PID_OUTS = ("outP", "outI", "outD", "outFF")
ATT_PIDS = {
    "pidRoll": "pid_roll",
    "pidPitch": "pid_pitch",
    "pidYaw": "pid_yaw",
    "pidRollRate": "pid_roll_rate",
    "pidPitchRate": "pid_pitch_rate",
    "pidYawRate": "pid_yaw_rate",
}
FLOAT_ABS, FLOAT_REL, INT_COUNTS = 1e-4, 1e-6, 1


@cache
def vectors(kind: str) -> dict:
    return json.loads((DATA / f"{kind}.json").read_text())


def cases(kind: str) -> list:
    return [pytest.param(c, id=c["name"]) for c in vectors(kind)["cases"]]


def float_diff(got: list, want: list) -> float:
    """The largest |got - want| beyond the relative allowance (NaN only matches None)."""
    worst = 0.0
    for g, w in zip(got, want, strict=True):
        if w is None:
            assert math.isnan(g)
            continue
        worst = max(worst, abs(float(g) - w) - FLOAT_REL * abs(w))
    return worst


def int_diff(got: list, want: list) -> int:
    return max((abs(int(g) - int(w)) for g, w in zip(got, want, strict=True)), default=0)


def _set(root, path: str, value) -> None:
    *parents, leaf = path.split(".")
    for p in parents:
        root = getattr(root, p)
    if leaf == "velocity_body":
        value = bool(value)
    elif leaf in MODE_AXES and parents[-1:] == ["mode"]:
        value = StabMode(value)
    setattr(root, leaf, value)


def _rows(case: dict):
    cols = case["columns"]
    n = len(next(iter(cols.values())))
    for i in range(n):
        yield i, {k: v[i] for k, v in cols.items()}


def _apply(objs: dict, values: dict) -> None:
    for path, v in values.items():
        head, _, rest = path.partition(".")
        _set(objs[head], rest, v)


# -- pid.c ---------------------------------------------------------------------------------
@pytest.mark.parametrize("case", cases("pid"))
def test_pid_matches_c(case):
    g = case["init"]
    pid = Pid()
    pid.init(0.0, g["kp"], g["ki"], g["kd"], g["kff"], g["dt"], g["rate"], g["cutoff"], g["filter"])
    pid.set_integral_limit(g["ilimit"])
    pid.outputLimit = F(g["olimit"])
    got = {k: [] for k in case["expected"]}
    for op in case["ops"]:
        if op[0] == "reset":
            pid.reset(op[1])
            continue
        pid.set_desired(op[1])
        got["output"].append(pid.update(op[2], bool(op[3])))
        for k in ("outP", "outI", "outD", "integ", "deriv"):
            got[k].append(getattr(pid, k))
    for k, want in case["expected"].items():
        assert float_diff(got[k], want) <= FLOAT_ABS, k


# -- attitude_pid_controller.c ---------------------------------------------------------------
@pytest.mark.parametrize("case", cases("attitude_controller"))
def test_attitude_controller_matches_c(case):
    att = AttitudeController()
    att.init(1.0 / 500)
    got = {k: [] for k in case["expected"]}
    for op in case["ops"]:
        if op[0] == "reset":
            att.reset_all_pid(*op[1:])
            continue
        _, actual, desired, gyro = op
        rates = att.correct_attitude_pid(*(F(v) for v in (*actual, *desired)))
        att.correct_rate_pid(*(F(v) for v in gyro), *rates)
        for k, v in zip(("rate_roll", "rate_pitch", "rate_yaw"), rates, strict=True):
            got[k].append(v)
        for k, v in zip(("roll", "pitch", "yaw"), att.actuator_output(), strict=True):
            got[k].append(v)
        for c_name, py_name in ATT_PIDS.items():
            for o in PID_OUTS:
                got[f"{c_name}.{o}"].append(getattr(getattr(att, py_name), o))
    for k, want in case["expected"].items():
        if k in ("roll", "pitch", "yaw"):
            assert int_diff(got[k], want) <= INT_COUNTS, k
        else:
            assert float_diff(got[k], want) <= FLOAT_ABS, k


# -- controller_pid.c (the controllerPid entry point) -------------------------------------------
def run_controller(case: dict) -> dict:
    ctrl = ControllerPid()
    control, sp, sensors, state = Control(), Setpoint(), SensorData(), State()
    objs = {"sp": sp, "sensors": sensors, "state": state}
    _apply(objs, case["constants"])
    modes = {i: m for i, m in case["modes"]}
    got = {k: [] for k in ("roll", "pitch", "yaw", "thrust")}
    for i, row in _rows(case):
        if i in modes:
            for axis, m in zip(MODE_AXES, modes[i], strict=True):
                setattr(sp.mode, axis, StabMode(m))
        _apply(objs, row)
        ctrl.update(control, sp, sensors, state, case["first_tick"] + i)
        for k in got:
            got[k].append(getattr(control, k))
    return got


@pytest.mark.parametrize("case", cases("controller_pid"))
def test_controller_pid_matches_c(case):
    got = run_controller(case)
    want = case["expected"]
    for k in ("roll", "pitch", "yaw"):
        assert int_diff(got[k], want[k]) <= INT_COUNTS, k
    assert float_diff(got["thrust"], want["thrust"]) <= FLOAT_ABS


# -- position_controller_pid.c ---------------------------------------------------------------
@pytest.mark.parametrize("case", cases("position_controller"))
def test_position_controller_matches_c(case):
    pos = PositionController()
    pos.init()
    sp, state, att = Setpoint(), State(), Attitude()
    objs = {"sp": sp, "state": state}
    _apply(objs, case["constants"])
    got = {k: [] for k in ("thrust", "roll", "pitch")}
    for _, row in _rows(case):
        if row.pop("reset", 0):
            p = state.position
            pos.reset_all_pid(p.x, p.y, p.z)
            pos.reset_all_filters()
        _apply(objs, row)
        got["thrust"].append(pos.position(att, sp, state))
        got["roll"].append(att.roll)
        got["pitch"].append(att.pitch)
    for k, want in case["expected"].items():
        assert float_diff(got[k], want) <= FLOAT_ABS, k


# -- power_distribution_quadrotor.c and motorsCompensateBatteryVoltage -------------------------
@pytest.mark.parametrize("case", cases("power_distribution"))
def test_power_distribution_matches_c(case):
    want = case["expected"]
    for i, row in _rows(case):
        control = Control(row["roll"], row["pitch"], row["yaw"], row["thrust"])
        m = power.control_motors(control, row["vbat"])
        assert m.uncapped == tuple(want["uncapped"][i])  # exact: integer arithmetic
        assert int_diff(m.bat_comp_uncapped, want["bat_comp"][i]) <= INT_COUNTS
        assert int_diff(m.pwm, want["pwm"][i]) <= INT_COUNTS
        assert m.is_capped == want["capped"][i]


def test_power_vectors_exercise_the_cap_and_the_cutoffs():
    rows = [r for c in vectors("power_distribution")["cases"] for r in c["expected"]["pwm"]]
    capped = [
        c for case in vectors("power_distribution")["cases"] for c in case["expected"]["capped"]
    ]
    assert any(capped) and not all(capped)
    assert any(65535 in r for r in rows) and any(0 in r for r in rows)


# -- planner.c and pptraj.c ------------------------------------------------------------------
def _vec(v) -> Vec3:
    return Vec3(*v)


def _traj_memory(spec: dict, offset: int) -> bytearray:
    mem = bytearray(offset + len(spec["pieces"]) * POLY4D_SIZE)
    for k, flat in enumerate(spec["pieces"]):
        struct.pack_into("<33f", mem, offset + k * POLY4D_SIZE, *flat)
    return mem


def _eval_dict(planner: Planner, t: float) -> dict:
    ev = planner.current_goal(t)
    d = {
        "state": int(planner.state),
        "finished": planner.is_finished(t),
        "valid": is_traj_eval_valid(ev),
    }
    if d["valid"]:
        d["yaw"] = ev.yaw
        for k in ("pos", "vel", "acc", "jerk", "omega"):
            v = getattr(ev, k)
            d[k] = [v.x, v.y, v.z]
    return d


def _planner_op(planner: Planner, case: dict, op: dict):
    kind = op["op"]
    if kind in ("takeoff", "land"):
        fn = planner.takeoff if kind == "takeoff" else planner.land
        return fn(
            _vec(op["pos"]), op["yaw"], op["height"], op["hover_yaw"], op["duration"], op["t"]
        )
    if kind == "go_to":
        return planner.go_to(
            op["relative"], op["linear"], _vec(op["pos"]), op["yaw"], op["duration"], op["t"]
        )
    e = op.get("eval")
    ev = e and TrajPoint(
        pos=_vec(e["pos"]),
        vel=_vec(e["vel"]),
        acc=_vec(e["acc"]),
        omega=Vec3(0.0, 0.0, e["omega_z"]),
        yaw=e["yaw"],
    )
    if kind == "go_to_from":
        return planner.go_to_from(
            ev, op["relative"], op["linear"], _vec(op["pos"]), op["yaw"], op["duration"], op["t"]
        )
    if kind == "spiral_from":
        return planner.spiral_from(
            ev,
            op["sideways"],
            op["clockwise"],
            op["angle"],
            op["r0"],
            op["rf"],
            op["ascent"],
            op["duration"],
            op["t"],
        )
    if kind == "start_trajectory":
        spec = case["trajectories"][op["traj"]]
        offset = 132 * (1 + op["traj"])
        traj = trajectory_from_memory(
            _traj_memory(spec, offset), offset, len(spec["pieces"]), op["t_begin"], op["timescale"]
        )
        return planner.start_trajectory(
            traj,
            op["reversed"],
            op["relative"],
            op["relative_yaw"],
            _vec(op["start"]),
            op["start_yaw"],
        )
    assert kind == "stop"
    planner.stop()
    return None


def run_planner(case: dict) -> list:
    planner, got = Planner(), []
    for op in case["ops"]:
        if op["op"] == "eval":
            got += [_eval_dict(planner, t) for t in op["times"]]
        else:
            ret = _planner_op(planner, case, op)
            if ret is not None:
                got.append(ret)
    return got


@pytest.mark.parametrize("case", cases("planner"))
def test_planner_matches_c(case):
    got = run_planner(case)
    want = case["expected"]["results"]
    assert len(got) == len(want)
    for i, (g, w) in enumerate(zip(got, want, strict=True)):
        if not isinstance(w, dict):
            assert g == w, f"return code {i}"
            continue
        assert (g["state"], g["finished"], g["valid"]) == (w["state"], w["finished"], w["valid"]), i
        if w["valid"]:
            assert float_diff([g["yaw"]], [w["yaw"]]) <= FLOAT_ABS, (i, "yaw")
            for k in ("pos", "vel", "acc", "jerk", "omega"):
                assert float_diff(g[k], w[k]) <= FLOAT_ABS, (i, k)


def test_vectors_name_the_firmware_they_came_from():
    for kind in (
        "pid",
        "attitude_controller",
        "controller_pid",
        "position_controller",
        "power_distribution",
        "planner",
    ):
        doc = vectors(kind)
        assert len(doc["firmware"]["commit"]) == 40
        assert "firmware_vectors.py" in doc["command"]
        assert doc["cases"], kind


# -- the API the stack uses ------------------------------------------------------------------
def test_controller_declares_the_firmware_groups_and_params_act():
    ctrl = ControllerPid()
    logs, params = ctrl.variables()
    names = [v.name for v in logs + params]
    assert len(names) == len(set(names))
    assert {n.split(".")[0] for n in names} == {
        "controller",
        "posCtl",
        "pid_attitude",
        "pid_rate",
        "posCtlPid",
        "velCtlPid",
    }
    by_name = {v.name: v for v in params}
    assert by_name["posCtlPid.thrustBase"].get() == 36000
    assert by_name["posCtlPid.thrustBase"].ctype == "uint16_t"
    assert all(v.persistent and v.set is not None for v in params)
    by_name["posCtlPid.thrustBase"].set(40000)
    sp, control = Setpoint(), Control()
    sp.mode.x = sp.mode.y = sp.mode.z = StabMode.ABS
    ctrl.update(control, sp, SensorData(), State(), 10)
    assert control.thrust == 40000.0  # on the setpoint: the thrust base alone
    ctrl.reset()  # a reboot: defaults again, the declared variables still bound
    assert by_name["posCtlPid.thrustBase"].get() == 36000
    assert {v.name: v for v in logs}["controller.actuatorThrust"].get() == 0.0


def test_trajectory_memory_bounds_are_checked():
    from nanoflie.firmware.cf2.pptraj import pieces_from_memory

    mem = bytes(4096)
    assert len(pieces_from_memory(mem, 4096 - 2 * POLY4D_SIZE, 2)) == 2
    with pytest.raises(ValueError, match="need"):
        pieces_from_memory(mem, 4096 - POLY4D_SIZE, 2)
