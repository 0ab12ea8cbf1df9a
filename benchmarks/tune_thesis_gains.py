"""The manual PID tuning procedure of thesis sec. 5.2.1, run on hover_mocap as a script.

For each loop (x/y, then z): start with Ki = Kd = 0 and a small Kp; step the reference and
raise Kp until the response no longer converges (it oscillates); back Kp off; raise Kd until
the overshoot is damped; finally raise Ki (z only: the hover thrust drifts with the battery)
until the steady-state error is gone. Every trial is a short seeded flight of the real
simulator. The result is printed as YAML for ``controller.thesis_pid`` and as a table.

    python benchmarks/tune_thesis_gains.py [--seed 0]
"""

from __future__ import annotations

import argparse
import json

from nanoflie.flight.outputs import compute_metrics
from nanoflie.flight.sim import fly
from nanoflie.scenario import load_scenario

XY_STEP = 0.5
Z_STEP = 0.5


def trial(gains: dict, axis: str, seed: int) -> dict:
    goal1 = [XY_STEP, 0.0, 1.0] if axis == "xy" else [0.0, 0.0, 1.0 + Z_STEP]
    sets = [f"controller.thesis_pid.{k}={v}" for k, v in gains.items()]
    sets += [
        "mission.takeoff.settle_s=6",
        f"mission.segments=[{{goal: [0,0,1], duration_s: 2, record: steps}}, "
        f"{{goal: {goal1}, duration_s: 8, record: steps}}, "
        "{goal: [0,0,1], duration_s: 8, record: steps}]",
    ]
    sc = load_scenario("hover_mocap", sets)
    m = compute_metrics(fly(sc, seed=seed))
    w = m.get("waypoints", {})
    kinds = ("xy",) if axis == "xy" else ("z_up", "z_down")
    rise = [w.get("rise_time_s", {}).get(k) for k in kinds]
    over = [w.get("overshoot_cm", {}).get(k) for k in kinds]
    conv = [w.get("convergence_s", {}).get(k) for k in kinds]
    ok = m["stable"] and all(v is not None for v in rise + over + conv)
    step_cm = 100 * (XY_STEP if axis == "xy" else Z_STEP)
    oscillates = (not ok) or max(over) > 0.5 * step_cm
    return {
        "ok": ok,
        "oscillates": oscillates,
        "rise": rise,
        "overshoot": over,
        "convergence": conv,
        "steady": [w.get("steady_state_cm", {}).get(k) for k in kinds],
    }


def tune(seed: int) -> dict:
    g = {
        "kp_xy_deg_m": 2.0,
        "kd_xy_deg_s_m": 0.0,
        "ki_xy_deg_ms": 0.0,
        "kp_z_pwm_m": 4000.0,
        "kd_z_pwm_s_m": 0.0,
        "ki_z_pwm_ms": 0.0,
    }
    log = []
    # x/y: Kp up until it oscillates
    kp = 2.0
    while kp < 100:
        r = trial({**g, "kp_xy_deg_m": kp}, "xy", seed)
        log.append(("xy", "kp", kp, r))
        if r["oscillates"]:
            break
        kp *= 1.4
    g["kp_xy_deg_m"] = round(kp / 1.4, 2)
    # Kd up until the overshoot is under 20 % of the step
    for kd in (1.0, 2.0, 3.0, 4.0, 6.0, 8.0, 10.0, 12.0):
        r = trial({**g, "kd_xy_deg_s_m": kd}, "xy", seed)
        log.append(("xy", "kd", kd, r))
        if r["ok"] and max(r["overshoot"]) < 0.2 * 100 * XY_STEP:
            break
    g["kd_xy_deg_s_m"] = kd
    # z: Kp up until it oscillates (a small Ki keeps it off the floor meanwhile)
    kp = 4000.0
    while kp < 200000:
        r = trial({**g, "kp_z_pwm_m": kp, "ki_z_pwm_ms": 0.25 * kp}, "z", seed)
        log.append(("z", "kp", kp, r))
        if r["oscillates"]:
            break
        kp *= 1.4
    g["kp_z_pwm_m"] = round(kp / 1.4)
    for kd in (1000.0, 2000.0, 3000.0, 4000.0, 6000.0):
        r = trial({**g, "kd_z_pwm_s_m": kd, "ki_z_pwm_ms": 0.25 * g["kp_z_pwm_m"]}, "z", seed)
        log.append(("z", "kd", kd, r))
        if r["ok"] and max(r["overshoot"]) < 0.25 * 100 * Z_STEP:
            break
    g["kd_z_pwm_s_m"] = kd
    # Ki: raise until the steady-state error is under 1 cm ("strong integral")
    for ki in (0.25, 0.5, 0.75, 1.0):
        kiv = round(ki * g["kp_z_pwm_m"])
        r = trial({**g, "ki_z_pwm_ms": kiv}, "z", seed)
        log.append(("z", "ki", kiv, r))
        if r["ok"] and max(abs(s) for s in r["steady"] if s is not None) < 1.0:
            break
    g["ki_z_pwm_ms"] = kiv
    return {"gains": g, "trials": [{"loop": a, "gain": b, "value": c, **d} for a, b, c, d in log]}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", default=None)
    args = p.parse_args()
    res = tune(args.seed)
    for t in res["trials"]:
        print(
            f"{t['loop']:2s} {t['gain']:2s} {t['value']:>9} ok={t['ok']!s:5} "
            f"osc={t['oscillates']!s:5} "
            f"rise={t['rise']} over={t['overshoot']} conv={t['convergence']} ss={t['steady']}"
        )
    print("controller:\n  thesis_pid:")
    for k, v in res["gains"].items():
        print(f"    {k}: {v}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(res, fh, indent=2)


if __name__ == "__main__":
    main()
