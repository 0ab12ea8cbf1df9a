"""The report's figures as PNG bytes: a run's trajectories and stage timing, a sweep's RMSE.

A run's own PNGs come first; a run without them gets its trajectory figures drawn from its TUM
files and the named scenario's mission (thesis figs. 7.11-7.25).
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from nanoflie.report.folders import RunFolder

__all__ = ["run_figures", "stage_timing", "sweep_figure", "timing_bars", "timing_summary"]

_OWN_FIGURES = ("hover_3d.png", "waypoints_3d.png", "axes.png")


def _png(fn, *args, **kwargs) -> bytes:
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "f.png"
        fn(out, *args, **kwargs)
        return out.read_bytes()


def run_figures(run: RunFolder) -> dict[str, bytes]:
    """Trajectory figures (own PNGs first, else drawn), then the run's other PNGs, timing."""
    figs: dict[str, bytes] = {}
    own = {p.name: p for p in sorted(run.path.glob("*.png"))}
    if any(name in own for name in _OWN_FIGURES):
        for name in _OWN_FIGURES:
            if name in own:
                figs[name] = own[name].read_bytes()
    else:
        figs.update(_drawn_trajectory_figures(run))
    for name, p in own.items():
        if name not in figs:
            figs[name] = p.read_bytes()
    stages = stage_timing_lists(run.metrics)
    if stages:
        from nanoflie.analysis import figures

        title = f"{run.metrics['scenario']}: per-stage time (fig. 7.10)"
        figs["timing (drawn)"] = _png(figures.plot_timing_breakdown, stages, title=title)
    return figs


def _drawn_trajectory_figures(run: RunFolder) -> dict[str, bytes]:
    import numpy as np

    from nanoflie.analysis import figures
    from nanoflie.analysis.trajectory import read_tum
    from nanoflie.flight.mission import Timeline

    gt_path = run.path / "ground_truth.tum"
    if run.scenario is None or not gt_path.is_file():
        return {}
    gt = read_tum(gt_path)
    if len(gt) < 2:
        return {}
    sc = run.scenario
    tl = Timeline.from_scenario(sc, np.array(sc.world.start_p, dtype=float))
    ref = np.array([tl.goal(t).p_BinW for t in gt.t])
    rec = np.array([tl.record_kind(t) for t in gt.t])
    est = read_tum(run.path / "estimate.tum") if (run.path / "estimate.tum").is_file() else None
    name = run.metrics["scenario"]
    out: dict[str, bytes] = {}
    hover = rec == "hover"
    if hover.any():
        rmse = (run.metrics.get("hover") or {}).get("rmse_cm", {}).get("xyz")
        out["hover_3d (drawn)"] = _png(
            figures.plot_hover_3d, gt.p[hover], ref[hover], title=name, rmse_cm=rmse
        )
    if (rec == "steps").any():
        goals = np.array([s[2] for s in tl.segments])
        out["waypoints_3d (drawn)"] = _png(
            figures.plot_waypoints_3d, gt.p[rec != "none"], goals, title=name
        )
    sel = rec != "none" if (rec != "none").any() else np.ones(len(gt), bool)
    t_sel = gt.t[sel]
    p_est = t_est = None
    if est is not None and len(est) > 0:
        keep = (est.t >= t_sel[0]) & (est.t <= t_sel[-1])
        p_est, t_est = (est.p[keep], est.t[keep]) if keep.any() else (None, None)
    out["axes (drawn)"] = _png(
        figures.plot_axes, t_sel, gt.p[sel], ref[sel], p_est=p_est, t_est=t_est, title=name
    )
    return out


def stage_timing(metrics: dict) -> dict | None:
    """Per-stage times: ``{stage: [ms per frame] | {"p50", "p95", "max", "mean"} | mean ms}``."""
    diag = (metrics.get("estimator") or {}).get("diagnostics") or {}
    for block in (diag, diag.get("slam") or {}):
        for key in ("timing_ms", "stage_ms", "stage_ms_mean"):
            timing = block.get(key) if isinstance(block, dict) else None
            if isinstance(timing, dict) and timing:
                return timing
    return None


def stage_timing_lists(metrics: dict) -> dict[str, list[float]] | None:
    timing = stage_timing(metrics)
    if not timing or not all(isinstance(v, list) and v for v in timing.values()):
        return None
    return {str(k): [float(x) for x in v if x is not None] for k, v in timing.items()}


def timing_summary(values: Any) -> dict[str, float | None]:
    if isinstance(values, dict):
        return {k: values.get(k) for k in ("mean", "p50", "p95", "max")}
    if isinstance(values, (int, float)):
        return {"mean": float(values), "p50": None, "p95": None, "max": None}
    from nanoflie.analysis.metrics import frame_time_stats

    vals = [float(v) for v in values if v is not None]
    return {"mean": sum(vals) / len(vals) if vals else None, **frame_time_stats(vals)}


def timing_bars(timing: dict, title: str) -> bytes:
    """Mean time per stage as horizontal bars (fig. 7.10 when only means are logged)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    names = list(timing)
    means = [timing_summary(timing[n])["mean"] or 0.0 for n in names]
    names = [_plain(n) for n in names]  # stage names and the title come from metrics.json
    fig = Figure(figsize=(6.4, 0.6 + 0.35 * len(names)), dpi=110)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    ax.barh(names[::-1], means[::-1], color="#1f77b4")
    ax.set_xlabel("mean time per frame [ms]")
    ax.set_title(_plain(title))
    ax.grid(alpha=0.3, axis="x")
    fig.tight_layout()
    return _savefig(fig)


def _savefig(fig) -> bytes:
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def _plain(text: str) -> str:
    """``text`` drawn as written: a ``$`` of a file's value would start matplotlib mathtext."""
    return str(text).replace("$", r"\$")


PLOT_LIMIT = 1e12  # larger values (a malformed summary's) break matplotlib's tick locator


def _plottable(v) -> float:
    """``v`` as a float matplotlib can place, NaN (not drawn) for None, inf or a huge value."""
    if isinstance(v, (int, float)) and abs(v) < PLOT_LIMIT:
        return float(v)
    return math.nan


def sweep_figure(summary: dict) -> bytes | None:
    """Hover RMSE (mean +/- std over seeds) against the first axis, one line per other setting."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    axes = summary.get("axes") or []
    rows = summary.get("rows") or []
    if not axes or not rows:
        return None
    first, rest = axes[0], axes[1:]
    fig = Figure(figsize=(6.4, 4.0), dpi=110)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault(tuple(r["point"][k] for k in rest), []).append(r)
    for key, group in groups.items():
        xs = [g["point"][first] for g in group]
        ys = [g["rmse_cm"]["xyz"]["mean"] for g in group]
        es = [g["rmse_cm"]["xyz"]["std"] or 0.0 for g in group]
        if not all(isinstance(x, (int, float)) and _plottable(x) == x for x in xs):
            xs = list(range(len(xs)))
        ys = [_plottable(y) for y in ys]
        es = [e if _plottable(e) == e and e >= 0 else 0.0 for e in es]
        pairs = ", ".join(f"{k.rsplit('.', 1)[-1]}={v}" for k, v in zip(rest, key, strict=True))
        label = _plain(pairs)
        line = ax.errorbar(xs, ys, yerr=es, marker="o", ms=4, capsize=3, label=label or "hover")
        for x, y, g in zip(xs, ys, group, strict=True):
            if g["stable_fraction"] is not None and g["stable_fraction"] < 1.0:
                ax.plot([x], [y], marker="x", ms=10, color=line[0].get_color())
    limit = _plottable((summary.get("sweep") or {}).get("unstable_rmse_cm"))
    if limit and math.isfinite(limit):
        ax.axhline(limit, color="#888888", ls="--", lw=1, label=f"unstable at {limit:g} cm")
    ax.set_xlabel(_plain(first.rsplit(".", 1)[-1]))
    ax.set_ylabel("hover RMSE xyz [cm]")
    name = (summary.get("sweep") or {}).get("name", "sweep")
    ax.set_title(_plain(f"{name} (x: not all seeds stable)"))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return _savefig(fig)
