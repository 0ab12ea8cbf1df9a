"""Thesis Table 7.5 in simulation: hover RMSE against pose lag, for both position controllers.

Runs hover_mocap, hover_mocap_lag75 and hover_mocap_lag100 with the thesis-style controller and
the predictive controller over N seeds (same seeds for both), and writes a JSON table with the
per-seed metrics and the mean/std. It measures; it asserts nothing.

    python benchmarks/lag_table.py --seeds 5 --json runs/lag_table.json
"""

from __future__ import annotations

import argparse
import json
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from nanoflie.flight.outputs import compute_metrics
from nanoflie.flight.sim import fly
from nanoflie.scenario import load_scenario

SCENARIOS = ("hover_mocap", "hover_mocap_lag75", "hover_mocap_lag100")
CONTROLLERS = ("thesis_pid", "predictive")


def _run(job: tuple[str, str, int, tuple[str, ...]]) -> dict:
    name, ctrl, seed, overrides = job
    sc = load_scenario(name, [f"controller.kind={ctrl}", *overrides])
    m = compute_metrics(fly(sc, seed=seed))
    return {
        "scenario": name,
        "controller": ctrl,
        "seed": seed,
        "stable": m["stable"],
        "failure": m.get("failure"),
        "hover": m.get("hover"),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--json", default=None)
    p.add_argument("--controllers", nargs="+", default=list(CONTROLLERS), choices=CONTROLLERS)
    p.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="override every run"
    )
    args = p.parse_args()
    jobs = [
        (s, c, k, tuple(args.set))
        for s in SCENARIOS
        for c in args.controllers
        for k in range(args.seeds)
    ]
    with ProcessPoolExecutor(args.workers) as ex:
        runs = list(ex.map(_run, jobs))
    table = []
    for s in SCENARIOS:
        for c in args.controllers:
            rs = [r for r in runs if r["scenario"] == s and r["controller"] == c]
            xyz = [r["hover"]["rmse_cm"]["xyz"] for r in rs if r["hover"]]
            row = {
                "scenario": s,
                "controller": c,
                "stable_fraction": float(np.mean([r["stable"] for r in rs])),
                "rmse_xyz_cm_mean": float(np.mean(xyz)) if xyz else None,
                "rmse_xyz_cm_std": float(np.std(xyz)) if xyz else None,
                "rmse_xyz_cm": xyz,
            }
            for ax in "xyz":
                v = [r["hover"]["rmse_cm"][ax] for r in rs if r["hover"]]
                row[f"rmse_{ax}_cm_mean"] = float(np.mean(v)) if v else None
            table.append(row)
            print(
                f"{s:20s} {c:11s} stable {row['stable_fraction']:.1f} "
                f"xyz {row['rmse_xyz_cm_mean']:.1f} +/- {row['rmse_xyz_cm_std']:.1f} cm  "
                f"{np.round(xyz, 1)}"
            )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"table": table, "runs": runs}, fh, indent=2)


if __name__ == "__main__":
    main()
