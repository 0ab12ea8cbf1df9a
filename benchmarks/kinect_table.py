"""Thesis Table 7.5, Kinect row, in simulation: hover on the raw detector and on the filter.

For each seed, ``hover_kinect`` flies twice: once with the raw thesis detector feeding the
controller, once with the tracking filter. Both detectors run on the same frames in every
flight (``mode: both``), so each run also scores the other one against the truth. Prints a table
and writes JSON with per-seed figures and the mean and std. It measures; it asserts nothing.

    nice -n 10 python benchmarks/kinect_table.py --seeds 5 --json runs/kinect_table.json

``--vehicle-delay`` instead measures the delay the filter's ``output_lead_s`` compensates: it
flies ``hover_mocap`` and finds the lag that best correlates the commanded tilt (g tan of the
setpoint's pitch and roll) with the vehicle's horizontal acceleration.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np

from nanoflie.core.constants import GRAVITY_M_S2
from nanoflie.flight.outputs import compute_metrics
from nanoflie.flight.sim import fly
from nanoflie.pose_sources.context import FlightObserver
from nanoflie.scenario import load_scenario

CONTROLS = ("raw", "filtered")
THESIS = {
    "rmse_cm": {"x": 4.3, "y": 5.4, "z": 1.9, "xyz": 7.2},
    "max_cm": {"x": 11.7, "y": 14.0, "z": 6.3, "xyz": 14.1},
}
ACCEPT_XYZ_CM = {"raw": 7.2, "filtered": 5.0}  # issue 4


def run_one(control: str, seed: int, scenario: str, overrides: list[str]) -> dict:
    sc = load_scenario(scenario, [*overrides, f"pose_source.kinect.control={control}"])
    t0 = time.perf_counter()
    m = compute_metrics(fly(sc, seed=seed))
    d = m["estimator"]["diagnostics"]
    return {
        "control": control,
        "seed": seed,
        "stable": m["stable"],
        "failure": m.get("failure"),
        "hover": m.get("hover"),
        "tracker_error_cm": {
            "raw": d["raw"].get("rmse_cm"),
            "filtered": d["filtered"].get("rmse_cm"),
        },
        "detection_rate": d["detection"]["rate"],
        "wrong_positions": d["detection"]["wrong"],
        "tracker_ms": d["tracker_ms"],
        "wall_s": time.perf_counter() - t0,
    }


def summarise(runs: list[dict]) -> list[dict]:
    rows = []
    for c in CONTROLS:
        rs = [r for r in runs if r["control"] == c]
        ok = [r for r in rs if r["stable"] and r["hover"]]
        row: dict = {
            "control": c,
            "runs": len(rs),
            "stable": len(ok),
            "acceptance_xyz_cm": ACCEPT_XYZ_CM[c],
        }
        for kind in ("rmse_cm", "max_cm"):
            for ax in ("x", "y", "z", "xyz"):
                v = [r["hover"][kind][ax] for r in ok]
                row[f"{kind}_{ax}"] = float(np.mean(v)) if v else None
        xyz = [r["hover"]["rmse_cm"]["xyz"] for r in ok]
        row["rmse_xyz_per_seed"] = xyz
        row["rmse_xyz_std"] = float(np.std(xyz)) if xyz else None
        row["worst_seed_xyz_cm"] = max(xyz) if xyz else None
        row["passes"] = bool(len(ok) == len(rs) and xyz and max(xyz) <= ACCEPT_XYZ_CM[c])
        for det in ("raw", "filtered"):
            v = [r["tracker_error_cm"][det]["xyz"] for r in ok if r["tracker_error_cm"][det]]
            row[f"tracker_error_{det}_cm"] = float(np.mean(v)) if v else None
        rates = [r["detection_rate"] for r in ok if r["detection_rate"] is not None]
        row["detection_rate_min"] = min(rates) if rates else None
        row["tracker_ms_p95_max"] = max(r["tracker_ms"]["p95"] for r in ok) if ok else None
        rows.append(row)
    return rows


def format_table(rows: list[dict]) -> str:
    def f(v):
        return "  -  " if v is None else f"{v:5.1f}"

    lines = [
        "control   stable  RMSE x     y     z   xyz (max xyz)  per seed        "
        "tracker err raw/filt cm  det.rate  pass"
    ]
    for r in rows:
        seeds = " ".join(f"{v:.1f}" for v in r["rmse_xyz_per_seed"])
        lines.append(
            f"{r['control']:9s} {r['stable']}/{r['runs']}   "
            f"{f(r['rmse_cm_x'])} {f(r['rmse_cm_y'])} "
            f"{f(r['rmse_cm_z'])} {f(r['rmse_cm_xyz'])} ({f(r['max_cm_xyz'])})  [{seeds}]  "
            f"{f(r['tracker_error_raw_cm'])} / {f(r['tracker_error_filtered_cm'])}  "
            f"{r['detection_rate_min']}  {'yes' if r['passes'] else 'NO'} "
            f"(<= {r['acceptance_xyz_cm']} cm)"
        )
    t = THESIS["rmse_cm"]
    lines.append(
        f"thesis    (real)  {t['x']:5.1f} {t['y']:5.1f} {t['z']:5.1f} {t['xyz']:5.1f} "
        f"({THESIS['max_cm']['xyz']:5.1f})"
    )
    return "\n".join(lines)


class _Recorder(FlightObserver):
    """Keeps the setpoints and the true positions of a flight."""

    def __init__(self) -> None:
        self.setpoints: list[tuple[float, float, float]] = []
        self.ticks: list[tuple[float, float, float]] = []

    def next_event_t(self) -> float:
        return math.inf

    def on_tick(self, t, sample) -> None:
        self.ticks.append((t, float(sample["p_gt"][0]), float(sample["p_gt"][1])))

    def on_setpoint(self, setpoint) -> None:
        self.setpoints.append((setpoint.t, setpoint.pitch_deg, setpoint.roll_deg))


def vehicle_delay(
    seed: int = 0, scenario: str = "hover_mocap", t_from_s: float = 15.0, max_lag_s: float = 0.5
) -> dict[str, float]:
    """Setpoint-to-acceleration delay per axis (s): the lag of the best correlation."""
    rec = _Recorder()
    fly(load_scenario(scenario), seed=seed, observers=[rec])
    tk = np.asarray(rec.ticks)
    sp = np.asarray(rec.setpoints)
    t = tk[:, 0]
    dt = float(np.median(np.diff(t)))
    box = np.ones(5) / 5.0  # 50 ms: tame the double differentiation
    keep = t >= t_from_s
    out = {}
    # +pitch flies +x, +roll flies -y (cflib convention)
    for axis, col, sign in (("x", 1, 1.0), ("y", 2, -1.0)):
        acc = np.convolve(np.gradient(np.gradient(tk[:, col], t), t), box, "same")[keep]
        cmd = sign * GRAVITY_M_S2 * np.tan(np.radians(np.interp(t, sp[:, 0], sp[:, col])))[keep]
        lags = range(int(max_lag_s / dt))
        corr = [np.corrcoef(cmd[: len(cmd) - k], acc[k:])[0, 1] for k in lags]
        out[axis] = float(np.argmax(corr) * dt)
        out[f"{axis}_corr"] = float(np.max(corr))
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--scenario", default="hover_kinect")
    p.add_argument("--hover-s", type=float, default=None, help="shorten the hover window")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--json", default=None)
    p.add_argument(
        "--vehicle-delay",
        action="store_true",
        help="measure the setpoint-to-acceleration delay on hover_mocap and exit",
    )
    args = p.parse_args(argv)
    if args.vehicle_delay:
        print(json.dumps(vehicle_delay(), indent=2))
        return 0
    overrides = list(args.set)
    if args.hover_s is not None:
        overrides.append(
            f"mission.segments=[{{goal: [0, 0, 1], duration_s: {args.hover_s}, record: hover}}]"
        )
    runs = []
    for seed in range(args.seeds):
        for c in CONTROLS:
            r = run_one(c, seed, args.scenario, overrides)
            runs.append(r)
            h = r["hover"]["rmse_cm"]["xyz"] if r["hover"] else None
            print(
                f"seed {seed} control {c}: stable {r['stable']} hover xyz {h} cm "
                f"({r['wall_s']:.0f} s)",
                file=sys.stderr,
                flush=True,
            )
    rows = summarise(runs)
    print(format_table(rows))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(
                {
                    "scenario": args.scenario,
                    "overrides": overrides,
                    "table": rows,
                    "runs": runs,
                    "thesis": THESIS,
                },
                fh,
                indent=2,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
