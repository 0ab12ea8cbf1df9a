"""Write the cf2 firmware reference vectors (tests/data/firmware/*.json) from the firmware's C.

    PYTHONPATH=FIRMWARE_DIR/build python tools/firmware_vectors.py --firmware FIRMWARE_DIR \\
        --commit SHA --describe TAG [--out tests/data/firmware]

FIRMWARE_DIR holds the SWIG module built by tools/build_firmware_bindings.sh. The inputs are
drawn here (seeded numpy Generators, rounded to short decimals so that C and Python read the
same float32), the C computes the outputs, and tests/firmware/test_cf2_firmware_vectors.py runs
the Python ports on the same inputs. The C module keeps its state in statics, so every case
runs in a fresh interpreter (a spawned process), which is a freshly booted firmware.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import firmware_vectors_cases as cases  # noqa: E402

C_NAMES = {"attitude_rate": "attitudeRate", "attitude_quaternion": "attitudeQuaternion"}


def out(x: float) -> float | None:
    """A float32 result as the shortest decimal that reads back to it (None for NaN)."""
    x = float(x)
    return None if math.isnan(x) else float(f"{x:.9g}")


def _cf():
    import cffirmware  # noqa: PLC0415 - from PYTHONPATH, in the worker process

    return cffirmware


def _set(obj, path: str, value) -> None:
    parts = [C_NAMES.get(p, p) for p in path.split(".")]
    for p in parts[:-1]:
        obj = getattr(obj, p)
    setattr(obj, parts[-1], bool(value) if parts[-1] == "velocity_body" else value)


def _rows(case: dict):
    cols = case["columns"]
    n = len(next(iter(cols.values())))
    for i in range(n):
        yield i, {k: v[i] for k, v in cols.items()}


# -- runners on the C (one case each, in a fresh process) ------------------------------------
def run_pid(case: dict) -> dict:
    cf = _cf()
    pid = cf.PidObject()
    g = case["init"]
    cf.pidInit(
        pid, 0.0, g["kp"], g["ki"], g["kd"], g["kff"], g["dt"], g["rate"], g["cutoff"], g["filter"]
    )
    cf.pidSetIntegralLimit(pid, g["ilimit"])
    pid.outputLimit = g["olimit"]
    res = {k: [] for k in ("output", "outP", "outI", "outD", "integ", "deriv")}
    for op in case["ops"]:
        if op[0] == "reset":
            cf.pidReset(pid, op[1])
            continue
        _, desired, measured, is_yaw = op
        cf.pidSetDesired(pid, desired)
        res["output"].append(out(cf.pidUpdate(pid, measured, bool(is_yaw))))
        for k in ("outP", "outI", "outD", "integ", "deriv"):
            res[k].append(out(getattr(pid, k)))
    return res


def run_controller(case: dict) -> dict:
    cf = _cf()
    cf.controllerPidInit()
    control, sp, sensors, state = cf.control_t(), cf.setpoint_t(), cf.sensorData_t(), cf.state_t()
    objs = {"sp": sp, "sensors": sensors, "state": state}
    for path, v in case["constants"].items():
        head, _, rest = path.partition(".")
        _set(objs[head], rest, v)
    res = {k: [] for k in ("roll", "pitch", "yaw", "thrust")}
    modes = dict((i, m) for i, m in case["modes"])
    for i, row in _rows(case):
        if i in modes:
            for axis, m in zip(cases.MODE_AXES, modes[i], strict=True):
                setattr(sp.mode, axis, m)
        for path, v in row.items():
            head, _, rest = path.partition(".")
            _set(objs[head], rest, v)
        cf.controllerPid(control, sp, sensors, state, case["first_tick"] + i)
        for k in ("roll", "pitch", "yaw"):
            res[k].append(int(getattr(control, k)))
        res["thrust"].append(out(control.thrust))
    return res


def run_attitude(case: dict) -> dict:
    cf = _cf()
    cf.attitudeControllerInit(1.0 / 500)
    pids = {n: getattr(cf.cvar, n) for n in cases.ATTITUDE_PIDS}
    res = {k: [] for k in ("rate_roll", "rate_pitch", "rate_yaw", "roll", "pitch", "yaw")}
    res.update({f"{n}.{o}": [] for n in pids for o in cases.PID_OUTS})
    for op in case["ops"]:
        if op[0] == "reset":
            cf.attitudeControllerResetAllPID(*op[1:])
            continue
        _, actual, desired, gyro = op
        rates = cf.attitudeControllerCorrectAttitudePID(*actual, *desired)
        cf.attitudeControllerCorrectRatePID(*gyro, *rates)
        for k, v in zip(("rate_roll", "rate_pitch", "rate_yaw"), rates, strict=True):
            res[k].append(out(v))
        for k, v in zip(
            ("roll", "pitch", "yaw"), cf.attitudeControllerGetActuatorOutput(), strict=True
        ):
            res[k].append(int(v))
        for n, p in pids.items():
            for o in cases.PID_OUTS:
                res[f"{n}.{o}"].append(out(getattr(p, o)))
    return res


def run_position(case: dict) -> dict:
    cf = _cf()
    cf.positionControllerInit()
    sp, state, att = cf.setpoint_t(), cf.state_t(), cf.attitude_t()
    objs = {"sp": sp, "state": state}
    for path, v in case["constants"].items():
        head, _, rest = path.partition(".")
        _set(objs[head], rest, v)
    res = {k: [] for k in ("thrust", "roll", "pitch")}
    for _, row in _rows(case):
        if row.pop("reset", 0):
            cf.positionControllerResetAllPID(state.position.x, state.position.y, state.position.z)
            cf.positionControllerResetAllfilters()
        for path, v in row.items():
            head, _, rest = path.partition(".")
            _set(objs[head], rest, v)
        res["thrust"].append(out(cf.positionController(att, sp, state)))
        res["roll"].append(out(att.roll))
        res["pitch"].append(out(att.pitch))
    return res


def run_power(case: dict) -> dict:
    cf = _cf()
    control = cf.control_t()
    control.controlMode = cf.controlModeLegacy
    res = {k: [] for k in ("uncapped", "bat_comp", "pwm", "capped")}
    for _, row in _rows(case):
        control.thrust, control.roll = row["thrust"], row["roll"]
        control.pitch, control.yaw = row["pitch"], row["yaw"]
        unc = cf.motors_thrust_uncapped_t()
        cf.powerDistribution(control, unc)
        m = [unc.motors.m1, unc.motors.m2, unc.motors.m3, unc.motors.m4]
        comp = cf.motors_thrust_uncapped_t()
        bc = [int(cf.motorsCompensateBatteryVoltage(i, float(m[i]), row["vbat"])) for i in range(4)]
        comp.motors.m1, comp.motors.m2, comp.motors.m3, comp.motors.m4 = bc
        pwm = cf.motors_thrust_pwm_t()
        capped = cf.powerDistributionCap(comp, pwm)
        res["uncapped"].append(m)
        res["bat_comp"].append(bc)
        res["pwm"].append([pwm.motors.m1, pwm.motors.m2, pwm.motors.m3, pwm.motors.m4])
        res["capped"].append(bool(capped))
    return res


def _eval_out(cf, ev) -> dict:
    if not cf.is_traj_eval_valid(ev):
        return {"valid": False}
    vec = {
        k: [out(getattr(ev, k).x), out(getattr(ev, k).y), out(getattr(ev, k).z)]
        for k in ("pos", "vel", "acc", "jerk", "omega")
    }
    return {"valid": True, "yaw": out(ev.yaw), **vec}


def _c_eval_in(cf, d: dict):
    ev = cf.traj_eval_zero()
    ev.pos, ev.vel, ev.acc = cf.mkvec(*d["pos"]), cf.mkvec(*d["vel"]), cf.mkvec(*d["acc"])
    ev.omega, ev.yaw = cf.mkvec(0.0, 0.0, d["omega_z"]), d["yaw"]
    return ev


def _c_traj(cf, spec: dict):
    traj = cf.piecewise_traj()
    pieces = cf.poly4d_malloc(len(spec["pieces"]))
    traj.pieces, traj.n_pieces = pieces, len(spec["pieces"])
    for i, flat in enumerate(spec["pieces"]):
        piece = cf.piecewise_get(traj, i)
        for dim in range(4):
            for k in range(8):
                cf.poly4d_set(piece, dim, k, flat[dim * 8 + k])
        piece.duration = flat[32]
    return traj, pieces


_ARGS = {  # planner.c entry points and the op fields they take after the planner
    "takeoff": ("plan_takeoff", ("pos", "yaw", "height", "hover_yaw", "duration", "t")),
    "land": ("plan_land", ("pos", "yaw", "height", "hover_yaw", "duration", "t")),
    "go_to": ("plan_go_to", ("relative", "linear", "pos", "yaw", "duration", "t")),
    "go_to_from": (
        "plan_go_to_from",
        ("eval", "relative", "linear", "pos", "yaw", "duration", "t"),
    ),
    "spiral_from": (
        "plan_spiral_from",
        ("eval", "sideways", "clockwise", "angle", "r0", "rf", "ascent", "duration", "t"),
    ),
}


def _planner_call(cf, planner, op: dict) -> int:
    name, fields = _ARGS[op["op"]]
    conv = {"pos": lambda v: cf.mkvec(*v), "eval": lambda v: _c_eval_in(cf, v)}
    args = [conv.get(f, lambda v: v)(op[f]) for f in fields]
    return getattr(cf, name)(planner, *args)


def run_planner(case: dict) -> dict:
    cf = _cf()
    planner = cf.planner()
    cf.plan_init(planner)
    keep, res = [], []  # keep: the uploaded trajectories stay alive while flown
    for op in case["ops"]:
        kind = op["op"]
        if kind == "eval":
            for t in op["times"]:
                ev = cf.plan_current_goal(planner, t)
                finished = bool(cf.plan_is_finished(planner, t))
                res.append({"state": int(planner.state), "finished": finished, **_eval_out(cf, ev)})
        elif kind == "start_trajectory":
            traj, pieces = _c_traj(cf, case["trajectories"][op["traj"]])
            keep.append((traj, pieces))
            traj.t_begin, traj.timescale = op["t_begin"], op["timescale"]
            start = cf.mkvec(*op["start"])
            res.append(
                cf.plan_start_trajectory(
                    planner,
                    traj,
                    op["reversed"],
                    op["relative"],
                    op["relative_yaw"],
                    start,
                    op["start_yaw"],
                )
            )
        elif kind == "stop":
            cf.plan_stop(planner)
        else:
            res.append(_planner_call(cf, planner, op))
    return {"results": res}


RUNNERS = {
    "pid": run_pid,
    "controller_pid": run_controller,
    "attitude_controller": run_attitude,
    "position_controller": run_position,
    "power_distribution": run_power,
    "planner": run_planner,
}


def _run(job: tuple[str, dict]) -> dict:
    kind, case = job
    return RUNNERS[kind](case)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--firmware", required=True, help="the firmware checkout (its build/)")
    ap.add_argument("--commit", required=True, help="the firmware commit the checkout is")
    ap.add_argument("--describe", default="", help="git describe of that commit")
    ap.add_argument("--out", default="tests/data/firmware")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(Path(args.firmware) / "build"))
    spawn = multiprocessing.get_context("spawn")
    outdir = Path(args.out)
    outdir.mkdir(parents=True, exist_ok=True)
    header = {
        "generated_by": "tools/firmware_vectors.py",
        "command": (
            "tools/build_firmware_bindings.sh FIRMWARE_DIR CMSIS_DIR && "
            "PYTHONPATH=FIRMWARE_DIR/build python tools/firmware_vectors.py "
            "--firmware FIRMWARE_DIR --commit "
            + args.commit
            + (f" --describe {args.describe}" if args.describe else "")
        ),
        "firmware": {
            "repository": "bitcraze/crazyflie-firmware",
            "commit": args.commit,
            "describe": args.describe,
            "platform": "cf2_defconfig",
        },
        "bindings": "make bindings_python, with bindings/cffirmware.i extended (in the build "
        "checkout only, by tools/build_firmware_bindings.sh) to also wrap pid.h, "
        "attitude_controller.h, position_controller.h, the six attitude PidObjects and "
        "motorsCompensateBatteryVoltage (copied unchanged from src/drivers/src/motors.c)",
    }
    for kind, make in cases.MAKERS.items():
        specs = make(np.random.default_rng(cases.SEEDS[kind]))
        env = {"PYTHONPATH": str(Path(args.firmware) / "build")}
        with ProcessPoolExecutor(
            max_workers=2,
            mp_context=spawn,
            max_tasks_per_child=1,
            initializer=_init_path,
            initargs=(env["PYTHONPATH"],),
        ) as ex:
            results = list(ex.map(_run, [(kind, s) for s in specs]))
        for spec, result in zip(specs, results, strict=True):
            spec["expected"] = result
        doc = {**header, "kind": kind, "tolerance": cases.TOLERANCE, "cases": specs}
        path = outdir / f"{kind}.json"
        path.write_text(json.dumps(doc, separators=(",", ":")) + "\n")
        print(f"{path}: {len(specs)} cases, {path.stat().st_size // 1024} KiB")
    return 0


def _init_path(path: str) -> None:
    sys.path.insert(0, path)


if __name__ == "__main__":
    raise SystemExit(main())
