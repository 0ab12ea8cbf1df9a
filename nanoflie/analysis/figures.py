"""PNG figures of a run, styled after the thesis's chapter 7.

- :func:`plot_hover_3d`: the hover trajectory around its target in 3-D (figs. 7.11, 7.13),
  always in the same box (target +/- ``hover_half_range_m``) so hover plots compare at a glance.
- :func:`plot_axes`: x, y and z against time (figs. 7.12, 7.14, 7.16): reference dashed,
  ground truth solid, estimate dotted.
- :func:`plot_waypoints_3d`: a waypoint circuit in 3-D (fig. 7.15).
- :func:`plot_controller_terms`: P, I and D contributions per axis (sec. 5.4 tuning).
- :func:`plot_battery`: hover throttle and battery voltage over the flight (figs. 7.2, 7.3).
- :func:`plot_timing_breakdown`: per-stage frame times (fig. 7.10).

Figures are drawn on the Agg canvas directly (no pyplot, no display, no global backend
change), so they are safe in worker processes and threads. Every function returns the path.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib as mpl
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from nanoflie.core.config import bounded
from nanoflie.core.errors import NanoflieError

__all__ = [
    "FigureError",
    "FigureStyle",
    "plot_hover_3d",
    "plot_axes",
    "plot_waypoints_3d",
    "plot_controller_terms",
    "plot_battery",
    "plot_timing_breakdown",
]

PathLike = str | os.PathLike
_AXES = ("x", "y", "z")


class FigureError(NanoflieError, ValueError):
    """Data handed to a figure has the wrong shape or is missing a series."""


@dataclasses.dataclass(frozen=True)
class FigureStyle:
    """Look of every figure.

    Attributes:
        dpi: resolution; the PNG is ``width_in * dpi`` by ``height_in * dpi`` pixels.
        width_in, height_in: figure size in inches.
        hover_half_range_m: half-width of the fixed box around the hover target (thesis: all
            hover plots share one scale).
        max_points: long series are decimated to at most this many points per line.
        battery_smooth_s: moving-average window for the thick battery and throttle lines.
        font_size: base font size in points.
    """

    dpi: int = bounded(110, 30, 600)
    width_in: float = bounded(6.4, 2.0, 30.0)
    height_in: float = bounded(4.8, 2.0, 30.0)
    hover_half_range_m: float = bounded(0.5, 0.01, 10.0)
    max_points: int = bounded(4000, 100, 10**6)
    battery_smooth_s: float = bounded(5.0, 0.0, 600.0)
    font_size: float = bounded(9.0, 4.0, 24.0)


_COLORS = {
    "x": "#d62728",
    "y": "#2ca02c",
    "z": "#1f77b4",
    "gt": "#222222",
    "ref": "#888888",
    "est": "#ff7f0e",
    "p": "#1f77b4",
    "i": "#2ca02c",
    "d": "#d62728",
    "sum": "#222222",
}


def _rc(style: FigureStyle) -> dict:
    return {
        "font.size": style.font_size,
        "axes.titlesize": style.font_size + 1,
        "axes.grid": True,
        "grid.alpha": 0.3,
        "lines.linewidth": 1.2,
        "legend.fontsize": style.font_size - 1,
        "legend.framealpha": 0.8,
    }


def _figure(style: FigureStyle) -> Figure:
    fig = Figure(figsize=(style.width_in, style.height_in), dpi=style.dpi)
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path: PathLike, style: FigureStyle) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=style.dpi, format="png")
    return path


def _points(p: object, name: str) -> np.ndarray:
    a = np.asarray(p, dtype=float)
    if a.ndim != 2 or a.shape[1] != 3:
        raise FigureError(f"{name} must have shape (N, 3), got {a.shape}")
    return a


def _axes_3d(fig: Figure) -> Any:
    ax: Any = fig.add_axes((0.0, 0.02, 0.92, 0.9), projection="3d")
    ax.view_init(elev=25, azim=-60)
    return ax


def _stride(n: int, style: FigureStyle) -> int:
    return max(1, -(-n // style.max_points))


def _target(p_ref: np.ndarray) -> np.ndarray:
    ref = np.asarray(p_ref, dtype=float)
    if ref.shape == (3,):
        return ref
    ref = _points(ref, "p_ref")
    return np.nanmean(ref, axis=0)


def plot_hover_3d(
    path: PathLike,
    p_gt: np.ndarray,
    p_ref: np.ndarray,
    title: str = "",
    rmse_cm: float | None = None,
    style: FigureStyle | None = None,
) -> Path:
    """3-D hover trajectory in a fixed box of +/- ``hover_half_range_m`` around the target.

    Args:
        p_gt: (N, 3) ground truth, metres.
        p_ref: (3,) target or (N, 3) reference; the box centres on its mean.
        rmse_cm: 3-D RMSE to print in the title (thesis fig. 7.11: "RMSE is ~7 cm").
    """
    style = style or FigureStyle()
    gt = _points(p_gt, "p_gt")
    c = _target(p_ref)
    h = style.hover_half_range_m
    k = _stride(len(gt), style)
    with mpl.rc_context(_rc(style)):
        fig = _figure(style)
        ax = _axes_3d(fig)
        ax.plot(
            gt[::k, 0], gt[::k, 1], gt[::k, 2], color=_COLORS["gt"], lw=0.9, label="ground truth"
        )
        ax.scatter([c[0]], [c[1]], [c[2]], color=_COLORS["x"], s=40, marker="x", label="target")
        for i, lo_hi in enumerate(
            ((c[0] - h, c[0] + h), (c[1] - h, c[1] + h), (c[2] - h, c[2] + h))
        ):
            (ax.set_xlim, ax.set_ylim, ax.set_zlim)[i](*lo_hi)
        ax.set_box_aspect((1, 1, 1))
        ax.set_xlabel("X [m]")
        ax.set_ylabel("Y [m]")
        ax.set_zlabel("Z [m]")
        full = title + (f"  (RMSE {rmse_cm:.1f} cm)" if rmse_cm is not None else "")
        ax.set_title(full.strip())
        ax.legend(loc="upper left")
        return _save(fig, path, style)


def plot_axes(
    path: PathLike,
    t: np.ndarray,
    p_gt: np.ndarray,
    p_ref: np.ndarray,
    p_est: np.ndarray | None = None,
    title: str = "",
    t_est: np.ndarray | None = None,
    y_half_range_m: float | None = None,
    style: FigureStyle | None = None,
) -> Path:
    """x, y and z against time in three stacked panels.

    Args:
        t: (N,) seconds for ``p_gt`` and ``p_ref`` (a (3,) ``p_ref`` is a constant target).
        p_est: optional (M, 3) estimate, on ``t_est`` (default: ``t``).
        y_half_range_m: fix each panel to the reference mean +/- this (hover plots share a
            scale); None autoscales (waypoints).
    """
    style = style or FigureStyle()
    tt = np.asarray(t, dtype=float)
    gt = _points(p_gt, "p_gt")
    if tt.shape != (len(gt),):
        raise FigureError(f"t must have shape ({len(gt)},), got {tt.shape}")
    ref = np.asarray(p_ref, dtype=float)
    ref = np.broadcast_to(ref, gt.shape) if ref.shape == (3,) else _points(ref, "p_ref")
    if len(ref) != len(gt):
        raise FigureError(f"p_ref has {len(ref)} rows, p_gt {len(gt)}; both follow t")
    est = te = None
    if p_est is not None:
        est = _points(p_est, "p_est")
        te = tt if t_est is None else np.asarray(t_est, dtype=float)
        if te.shape != (len(est),):
            raise FigureError(f"t_est must have shape ({len(est)},), got {te.shape}")
    k = _stride(len(tt), style)
    with mpl.rc_context(_rc(style)):
        fig = _figure(style)
        axs = fig.subplots(3, 1, sharex=True)
        for i, (ax, name) in enumerate(zip(axs, _AXES, strict=True)):
            ax.plot(tt[::k], ref[::k, i], ls="--", color=_COLORS["ref"], label="reference")
            ax.plot(tt[::k], gt[::k, i], ls="-", color=_COLORS[name], label="ground truth")
            if est is not None and te is not None:
                ke = _stride(len(te), style)
                ax.plot(
                    te[::ke], est[::ke, i], ls=":", color=_COLORS["est"], lw=1.5, label="estimate"
                )
            if y_half_range_m is not None:
                m = float(np.nanmean(ref[:, i]))
                ax.set_ylim(m - y_half_range_m, m + y_half_range_m)
            ax.set_ylabel(f"{name.upper()} [m]")
        axs[0].legend(loc="upper right", ncol=3)
        axs[-1].set_xlabel("time [s]")
        if title:
            axs[0].set_title(title)
        fig.align_ylabels(axs)
        fig.subplots_adjust(left=0.12, right=0.97, top=0.93, bottom=0.1, hspace=0.12)
        return _save(fig, path, style)


def plot_waypoints_3d(
    path: PathLike,
    p_gt: np.ndarray,
    waypoints: np.ndarray,
    p_est: np.ndarray | None = None,
    title: str = "",
    style: FigureStyle | None = None,
) -> Path:
    """3-D circuit of numbered waypoints with the ground-truth (and estimated) path."""
    style = style or FigureStyle()
    gt = _points(p_gt, "p_gt")
    wp = _points(waypoints, "waypoints")
    k = _stride(len(gt), style)
    with mpl.rc_context(_rc(style)):
        fig = _figure(style)
        ax = _axes_3d(fig)
        ax.plot(
            gt[::k, 0], gt[::k, 1], gt[::k, 2], color=_COLORS["gt"], lw=0.9, label="ground truth"
        )
        pts = [gt, wp]
        if p_est is not None:
            est = _points(p_est, "p_est")
            ke = _stride(len(est), style)
            ax.plot(
                est[::ke, 0],
                est[::ke, 1],
                est[::ke, 2],
                ls=":",
                color=_COLORS["est"],
                lw=1.4,
                label="estimate",
            )
            pts.append(est)
        ax.scatter(
            wp[:, 0],
            wp[:, 1],
            wp[:, 2],
            color=_COLORS["x"],
            s=40,
            marker="o",
            label="waypoints",
            depthshade=False,
        )
        for n, w in enumerate(wp, start=1):
            ax.text(w[0], w[1], w[2], f" {n}", color=_COLORS["x"])
        allp = np.vstack(pts)
        lo, hi = np.nanmin(allp, axis=0), np.nanmax(allp, axis=0)
        mid, half = (lo + hi) / 2, max(float(np.max(hi - lo)) / 2, 0.25) * 1.05
        ax.set_xlim(mid[0] - half, mid[0] + half)
        ax.set_ylim(mid[1] - half, mid[1] + half)
        ax.set_zlim(mid[2] - half, mid[2] + half)
        ax.set_box_aspect((1, 1, 1))
        ax.set_xlabel("X [m]")
        ax.set_ylabel("Y [m]")
        ax.set_zlabel("Z [m]")
        if title:
            ax.set_title(title)
        ax.legend(loc="upper left")
        return _save(fig, path, style)


def plot_controller_terms(
    path: PathLike,
    t: np.ndarray,
    terms: Mapping[str, Mapping[str, np.ndarray]],
    title: str = "",
    units: Mapping[str, str] | None = None,
    style: FigureStyle | None = None,
) -> Path:
    """P, I and D contributions (and their sum) of each position controller against time.

    Args:
        terms: ``{axis: {"p": (N,), "i": (N,), "d": (N,)}}`` for any axes (x, y, z, yaw).
        units: optional unit per axis for the y labels, e.g. ``{"x": "deg", "z": "thrust"}``.
    """
    style = style or FigureStyle()
    tt = np.asarray(t, dtype=float)
    if not terms:
        raise FigureError("terms is empty; pass {axis: {'p': ..., 'i': ..., 'd': ...}}")
    k = _stride(len(tt), style)
    with mpl.rc_context(_rc(style)):
        fig = _figure(style)
        axs = np.atleast_1d(fig.subplots(len(terms), 1, sharex=True))
        for ax, (axis, parts) in zip(axs, terms.items(), strict=True):
            missing = [c for c in ("p", "i", "d") if c not in parts]
            if missing:
                raise FigureError(f"terms['{axis}'] lacks {', '.join(missing)}; need p, i and d")
            arrs = {c: np.asarray(parts[c], dtype=float) for c in ("p", "i", "d")}
            for c, a in arrs.items():
                if a.shape != tt.shape:
                    raise FigureError(f"terms['{axis}']['{c}'] has shape {a.shape}, t {tt.shape}")
                ax.plot(tt[::k], a[::k], color=_COLORS[c], lw=1.0, label=c.upper())
            total = arrs["p"] + arrs["i"] + arrs["d"]
            ax.plot(tt[::k], total[::k], color=_COLORS["sum"], lw=1.4, ls="--", label="sum")
            unit = (units or {}).get(axis)
            ax.set_ylabel(f"{axis} [{unit}]" if unit else str(axis))
        axs[0].legend(loc="upper right", ncol=4)
        axs[-1].set_xlabel("time [s]")
        if title:
            axs[0].set_title(title)
        fig.align_ylabels(axs)
        fig.subplots_adjust(left=0.12, right=0.97, top=0.93, bottom=0.1, hspace=0.12)
        return _save(fig, path, style)


def _moving_average(t: np.ndarray, y: np.ndarray, window_s: float) -> np.ndarray:
    if window_s <= 0 or len(t) < 2:
        return y
    dt = float(np.median(np.diff(t)))
    n = int(round(window_s / dt)) if dt > 0 else 1
    if n <= 1:
        return y
    n = min(n, len(y))
    kernel = np.ones(n) / n
    pad = np.pad(y, (n // 2, n - 1 - n // 2), mode="edge")
    return np.convolve(pad, kernel, mode="valid")


def plot_battery(
    path: PathLike,
    t: np.ndarray,
    vbat: np.ndarray,
    thrust_frac: np.ndarray,
    title: str = "",
    style: FigureStyle | None = None,
) -> Path:
    """Hover throttle (%) and battery voltage (V) against time in minutes (figs. 7.2, 7.3).

    Thin lines are the raw samples, thick lines a ``battery_smooth_s`` moving average.
    """
    style = style or FigureStyle()
    tt = np.asarray(t, dtype=float)
    v = np.asarray(vbat, dtype=float)
    th = np.asarray(thrust_frac, dtype=float)
    if v.shape != tt.shape or th.shape != tt.shape:
        raise FigureError(f"vbat {v.shape} and thrust_frac {th.shape} must match t {tt.shape}")
    k = _stride(len(tt), style)
    tm = tt / 60.0
    with mpl.rc_context(_rc(style)):
        fig = _figure(style)
        ax_t, ax_v = fig.subplots(2, 1, sharex=True)
        ax_t.plot(tm[::k], 100 * th[::k], color=_COLORS["z"], lw=0.4, alpha=0.5)
        ax_t.plot(
            tm[::k],
            100 * _moving_average(tt, th, style.battery_smooth_s)[::k],
            color=_COLORS["z"],
            lw=1.8,
            label="hover throttle",
        )
        ax_t.set_ylabel("throttle [%]")
        ax_v.plot(tm[::k], v[::k], color=_COLORS["x"], lw=0.4, alpha=0.5)
        ax_v.plot(
            tm[::k],
            _moving_average(tt, v, style.battery_smooth_s)[::k],
            color=_COLORS["x"],
            lw=1.8,
            label="battery",
        )
        ax_v.set_ylabel("voltage [V]")
        ax_v.set_xlabel("time [minutes]")
        ax_t.legend(loc="upper left")
        ax_v.legend(loc="upper right")
        if title:
            ax_t.set_title(title)
        fig.align_ylabels([ax_t, ax_v])
        fig.subplots_adjust(left=0.12, right=0.97, top=0.93, bottom=0.1, hspace=0.12)
        return _save(fig, path, style)


def plot_timing_breakdown(
    path: PathLike,
    stage_ms: Mapping[str, Sequence[float]],
    title: str = "",
    style: FigureStyle | None = None,
) -> Path:
    """Per-stage frame times (fig. 7.10).

    When every stage has one value per frame, the top panel stacks the stages over the frame
    index; the bottom panel is a box plot per stage (always).
    """
    style = style or FigureStyle()
    if not stage_ms:
        raise FigureError("stage_ms is empty; pass {stage name: [ms per frame, ...]}")
    names = list(stage_ms)
    data = [np.asarray(stage_ms[n], dtype=float) for n in names]
    if any(d.ndim != 1 or d.size == 0 for d in data):
        raise FigureError("each stage needs a non-empty 1-D list of times in ms")
    stacked = len({d.size for d in data}) == 1
    with mpl.rc_context(_rc(style)):
        fig = _figure(style)
        if stacked:
            ax_s, ax_b = fig.subplots(2, 1)
            n = data[0].size
            k = _stride(n, style)
            frames = np.arange(n)[::k]
            ys = [np.nan_to_num(d[::k]) for d in data]
            ax_s.stackplot(frames, *ys, labels=names, step="mid", alpha=0.85)
            ax_s.set_xlabel("frame")
            ax_s.set_ylabel("time [ms]")
            ax_s.legend(loc="upper right", ncol=min(4, len(names)))
            ax_s.set_xlim(frames[0], max(frames[-1], 1))
        else:
            ax_b = fig.subplots(1, 1)
            ax_s = ax_b
        ax_b.boxplot(
            [d[np.isfinite(d)] for d in data],
            tick_labels=names,
            showfliers=True,
            flierprops={"markersize": 2},
        )
        ax_b.set_ylabel("time [ms]")
        if title:
            ax_s.set_title(title)
        fig.subplots_adjust(left=0.12, right=0.97, top=0.93, bottom=0.1, hspace=0.35)
        return _save(fig, path, style)
