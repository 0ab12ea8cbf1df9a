"""A :class:`~nanoflie.flight.loop.FlightResult` into metrics.json, TUM files and figures."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from nanoflie.analysis import figures
from nanoflie.analysis.metrics import StepEvent, ate, hover_metrics, to_jsonable, waypoint_metrics
from nanoflie.analysis.trajectory import Trajectory, write_tum
from nanoflie.core.config import staged_dir
from nanoflie.flight.loop import FlightResult


def step_events(result: FlightResult) -> list[StepEvent]:
    """Goal changes inside ``record: steps`` segments, each scored until the next change."""
    events = []
    segs = result.timeline.segments
    for prev, seg in zip(segs[:-1], segs[1:], strict=True):
        t0, t1, goal, _, rec = seg
        if rec != "steps":
            continue
        delta = goal - prev[2]
        if np.max(np.abs(delta)) < 1e-6:
            continue
        axis = "xyz"[int(np.argmax(np.abs(delta)))]
        t_end = min(t1, result.duration_s)
        if t_end - t0 < 0.5:
            continue
        events.append(StepEvent(t0, t_end, axis, tuple(prev[2]), tuple(goal)))
    return events


def trajectories(result: FlightResult) -> tuple[Trajectory, Trajectory]:
    a = result.log.arrays()
    gt = Trajectory(a["t"], a["p_gt"], a["q_gt"])
    est = result.log.estimates if result.scored_estimates is None else result.scored_estimates
    if est:
        t = np.array([e.t for e in est])
        order = np.argsort(t, kind="stable")
        keep = np.concatenate([[True], np.diff(t[order]) > 0]) if len(order) else order
        idx = order[keep]
        e_traj = Trajectory(
            t[idx],
            np.array([est[i].p_BinW for i in idx]),
            np.array([est[i].q_WtoB_wxyz for i in idx]),
        )
    else:
        e_traj = Trajectory.empty()
    return gt, e_traj


def _pose_loss_metrics(result: FlightResult) -> dict:
    """Episodes without a pose, the longest one (s) and whether the vehicle landed blind."""
    episodes = [
        (t1 if t1 is not None else result.duration_s) - t0 for t0, t1, _ in result.pose_loss
    ]
    return {
        "episodes": len(episodes),
        "longest_s": float(max(episodes, default=0.0)),
        "landed_blind": any(kind == "landed" for _, _, kind in result.pose_loss),
    }


def _estimator_metrics(result: FlightResult) -> dict:
    """The estimate's ATE against the ground truth, and the source's diagnostics."""
    gt, est = trajectories(result)
    est_block: dict = {"name": result.estimator_name, "frames": len(est), "lost_frames": 0}
    if len(est) >= 3:
        e = ate(gt, est, align="none", max_dt=0.006)
        est_block.update(
            {"ate_rmse_cm": e["rmse_cm"], "ate_max_cm": e["max_cm"], "scale_error_pct": None}
        )
    diag = result.source_diagnostics or {}
    score = diag.get("score") if isinstance(diag, dict) else None
    if result.scored_estimates is not None and len(est) >= 3:
        # The source's own estimator (the VI-SLAM), scored from the files written beside the
        # metrics, as evo does (`evo_ape tum ground_truth.tum estimate.tum [-a | -as]`).
        se3 = ate(gt, est, align="se3", max_dt=0.01)
        sim3 = ate(gt, est, align="sim3", max_dt=0.01)
        est_block = {
            "name": result.estimator_name,
            "frames": len(est),
            "control_poses": len(result.log.estimates),
            "ate_rmse_cm": se3["rmse_cm"],
            "ate_max_cm": se3["max_cm"],
            "ate_sim3_rmse_cm": sim3["rmse_cm"],
            "ate_unaligned_rmse_cm": ate(gt, est, align="none", max_dt=0.01)["rmse_cm"],
            "scale_error_pct": (score or {}).get("scale_error_pct"),
            "scale_sim3": sim3["scale"],
        }
    est_block.update(_outcome(diag))
    if diag:
        est_block["diagnostics"] = diag
    return est_block


def _outcome(diag: dict) -> dict:
    """``status``, ``initialised`` and ``lost_s`` of a source whose estimator reports them."""
    slam = diag.get("slam") if isinstance(diag, dict) else None
    outcome = slam.get("outcome") if isinstance(slam, dict) else None
    if not isinstance(outcome, dict):
        return {}
    keys = ("status", "initialised", "lost_s", "reason")
    return {k: outcome[k] for k in keys if k in outcome}


def estimator_failure(metrics: dict) -> str | None:
    """A sentence when the estimator did not deliver (never initialised, lost, no pose)."""
    est = metrics.get("estimator") or {}
    name = est.get("name", "the estimator")
    if est.get("status") not in (None, "ok"):
        return f"estimator {name}: {est['status']}: {est.get('reason', '')}".rstrip(": ")
    if est.get("frames", 1) == 0:
        return f"estimator {name}: the pose source never delivered a pose"
    return None


def compute_metrics(result: FlightResult) -> dict:
    a = result.log.arrays()
    out: dict = {
        "scenario": result.scenario.name,
        "seed": int(result.seed),
        "duration_s": float(result.duration_s),
        "stable": bool(result.stable),
    }
    if not result.stable:
        out["failure"] = result.failure
    out["pose_loss"] = _pose_loss_metrics(result)
    hover = a["record"] == "hover"
    if hover.any():
        out["hover"] = hover_metrics(a["p_ref"][hover], a["p_gt"][hover])
        out["hover"]["window_s"] = float(hover.sum() * 0.01)
    steps = step_events(result)
    if steps:
        out["waypoints"] = waypoint_metrics(a["t"], a["p_gt"], steps)
    out["estimator"] = _estimator_metrics(result)
    if out["estimator"]["frames"] == 0 and out["stable"]:
        out["stable"] = False  # a flight on a source that never gave a pose is no success
        out["failure"] = estimator_failure(out)
    out["realtime_factor"] = float(result.realtime_factor)
    if result.flight_time_s is not None:
        out["flight_time_s"] = float(result.flight_time_s)
    v = result.vehicle
    out["vehicle"] = {
        "hover_throttle_start": _mean_window(a, 0.0, 0.2),
        "hover_throttle_end": _mean_window(a, 0.8, 1.0),
        "vbat_end_v": float(a["vbat"][-1]) if len(a["vbat"]) else None,
        "motor_gain": [float(g) for g in v.motor_gain],
        "downlink_bytes_s": float(v.downlink_bytes_s),
    }
    return to_jsonable(out)


def _mean_window(a: dict, f0: float, f1: float) -> float | None:
    rec = a["record"] != "none"
    if not rec.any():
        return None
    idx = np.flatnonzero(rec)
    n = len(idx)
    sel = idx[int(f0 * n) : max(int(f0 * n) + 1, int(f1 * n))]
    return float(np.mean(a["thrust_frac"][sel]))


def write_outputs(result: FlightResult, out_dir: Path, with_figures: bool = True) -> dict:
    """Write the run folder; the files go to a temporary sibling first and replace those of
    ``out_dir`` only once all are written (a failed or killed write leaves ``out_dir`` as it
    was)."""
    metrics = compute_metrics(result)
    with staged_dir(out_dir) as tmp:
        (tmp / "metrics.json").write_text(json.dumps(metrics, indent=2, sort_keys=False) + "\n")
        gt, est = trajectories(result)
        write_tum(tmp / "ground_truth.tum", gt)
        write_tum(tmp / "estimate.tum", est)
        write_scenario(result.scenario, tmp / "scenario.yaml")
        if with_figures:
            write_figures(result, tmp, metrics)
    return metrics


def is_run_of(out_dir: Path, scenario: str, seed: int) -> bool:
    """Whether ``out_dir`` holds the outputs of a flight of ``scenario`` with ``seed`` (an
    earlier run of the same flight, which may be overwritten without ``--force``)."""
    try:
        m = json.loads((Path(out_dir) / "metrics.json").read_text())
    except (OSError, ValueError):
        return False
    return isinstance(m, dict) and m.get("scenario") == scenario and m.get("seed") == seed


def write_scenario(sc, path: Path) -> Path:
    """The resolved scenario (defaults and ``--set`` overrides applied): reloads to the same."""
    import yaml

    from nanoflie.core.config import to_dict

    def plain(x):  # YAML-safe types, floats kept exact
        if isinstance(x, dict):
            return {str(k): plain(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [plain(v) for v in x]
        if isinstance(x, np.generic):
            return x.item()
        return x

    path.write_text(yaml.safe_dump(plain(to_dict(sc)), sort_keys=False))
    return path


def write_figures(result: FlightResult, out_dir: Path, metrics: dict) -> list[Path]:
    a = result.log.arrays()
    paths = []
    name = result.scenario.name
    rec = a["record"] != "none"
    sel = rec if rec.any() else np.ones(len(a["t"]), bool)
    est = result.log.estimates
    t_est = np.array([e.t for e in est]) if est else None
    p_est = np.array([e.p_BinW for e in est]) if est else None
    if "hover" in metrics:
        h = a["record"] == "hover"
        paths.append(
            figures.plot_hover_3d(
                out_dir / "hover_3d.png",
                a["p_gt"][h],
                a["p_ref"][h],
                title=name,
                rmse_cm=metrics["hover"]["rmse_cm"]["xyz"],
            )
        )
    if "waypoints" in metrics:
        goals = np.array([s[2] for s in result.timeline.segments])
        paths.append(
            figures.plot_waypoints_3d(
                out_dir / "waypoints_3d.png", a["p_gt"][sel], goals, title=name
            )
        )
    paths.append(
        figures.plot_axes(
            out_dir / "axes.png",
            a["t"][sel],
            a["p_gt"][sel],
            a["p_ref"][sel],
            p_est=p_est,
            t_est=t_est,
            title=name,
        )
    )
    if result.log.terms_t:
        t_terms = np.array(result.log.terms_t)
        terms = {ax: {k: np.array(v) for k, v in d.items()} for ax, d in result.log.terms.items()}
        paths.append(
            figures.plot_controller_terms(
                out_dir / "controller_terms.png", t_terms, terms, title=name
            )
        )
    paths.append(
        figures.plot_battery(
            out_dir / "battery.png", a["t"], a["vbat"], a["thrust_frac"], title=name
        )
    )
    return paths
