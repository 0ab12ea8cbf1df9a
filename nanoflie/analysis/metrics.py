"""Flight and estimator metrics for ``metrics.json`` (docs/design.md), following thesis ch. 7.

- Hover (thesis ch. 7.4, Table 7.5): per-axis and 3-D Euclidean RMSE and maximum of the
  error between the reference and the ground-truth position, in cm.
- Step response (thesis sec. 5.2.1, Tables 7.6-7.8): rise time, overshoot, convergence time
  and steady-state error for each waypoint step, averaged per step type (xy, z_up, z_down).
- Estimator: absolute trajectory error with no, SE(3) or Sim(3) alignment (Umeyama 1991),
  computed as evo's ``evo_ape tum gt.tum est.tum [-a | -as]`` does; the Sim(3) scale error;
  frame time percentiles.

Every public function returns plain, JSON-serialisable values (see :func:`to_jsonable`):
Python floats rounded to ``ndigits``, ``None`` for a value that does not exist (a step that
was never reached), no numpy types.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any, Literal

import numpy as np

from nanoflie.analysis.trajectory import Trajectory, associate
from nanoflie.core.config import bounded
from nanoflie.core.errors import NanoflieError

__all__ = [
    "MetricsError",
    "StepMetricsOptions",
    "StepEvent",
    "StepResult",
    "to_jsonable",
    "hover_metrics",
    "step_response_metrics",
    "waypoint_metrics",
    "step_kind",
    "umeyama",
    "ate",
    "scale_error_pct",
    "frame_time_stats",
    "stability",
]

_AXES = ("x", "y", "z")
_STEP_KINDS = ("xy", "z_up", "z_down")
NDIGITS = 6


class MetricsError(NanoflieError, ValueError):
    """Inputs to a metric are inconsistent (shapes, unknown axis or alignment)."""


# ----------------------------------------------------------------------------- JSON


def to_jsonable(obj: Any, ndigits: int = NDIGITS) -> Any:
    """Convert ``obj`` to plain JSON types.

    numpy scalars and arrays become Python numbers and lists, dataclasses and mappings become
    dicts (string keys), tuples become lists, floats are rounded to ``ndigits`` decimals and
    NaN or inf become ``None`` (JSON has no NaN).
    """
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        x = float(obj)
        return round(x, ndigits) if math.isfinite(x) else None
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_jsonable(getattr(obj, f.name), ndigits) for f in dataclasses.fields(obj)}
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v, ndigits) for k, v in obj.items()}
    if isinstance(obj, np.ndarray):
        return [to_jsonable(v, ndigits) for v in obj.tolist()]
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v, ndigits) for v in obj]
    raise MetricsError(f"cannot convert {type(obj).__name__} to JSON; pass numbers, lists, dicts")


def _mean_or_none(values: Sequence[float | None]) -> float | None:
    vals = [v for v in values if v is not None and math.isfinite(v)]
    return float(np.mean(vals)) if vals else None


# ----------------------------------------------------------------------------- hover


def _as_points(p: Any, name: str) -> np.ndarray:
    a = np.asarray(p, dtype=float)
    if a.ndim != 2 or a.shape[1] != 3:
        raise MetricsError(f"{name} must have shape (N, 3), got {a.shape}")
    return a


def hover_metrics(p_ref: np.ndarray, p_gt: np.ndarray) -> dict:
    """RMSE and maximum of ``p_gt - p_ref`` per axis and in 3-D (Euclidean), in cm.

    Args:
        p_ref: (3,) fixed target or (N, 3) reference, metres.
        p_gt: (N, 3) ground-truth positions over the hover window, metres. Rows with NaN
            are ignored.

    Returns:
        ``{"rmse_cm": {"x","y","z","xyz"}, "max_cm": {...}, "n": int}``; values are None
        when no valid sample is left.
    """
    gt = _as_points(p_gt, "p_gt")
    ref = np.asarray(p_ref, dtype=float)
    if ref.shape == (3,):
        ref = np.broadcast_to(ref, gt.shape)
    elif ref.shape != gt.shape:
        raise MetricsError(f"p_ref must have shape (3,) or {gt.shape}, got {ref.shape}")
    err = gt - ref
    err = err[np.all(np.isfinite(err), axis=1)] * 100.0
    keys = (*_AXES, "xyz")
    if len(err) == 0:
        none = dict.fromkeys(keys)
        return {"rmse_cm": dict(none), "max_cm": dict(none), "n": 0}
    cols = [err[:, 0], err[:, 1], err[:, 2], np.linalg.norm(err, axis=1)]
    rmse = {k: float(np.sqrt(np.mean(c**2))) for k, c in zip(keys, cols, strict=True)}
    mx = {k: float(np.max(np.abs(c))) for k, c in zip(keys, cols, strict=True)}
    return to_jsonable({"rmse_cm": rmse, "max_cm": mx, "n": len(err)})


# ----------------------------------------------------------------------------- steps


@dataclasses.dataclass(frozen=True)
class StepMetricsOptions:
    """How step-response metrics are measured (thesis sec. 5.2.1).

    Attributes:
        rise_fraction: the step has risen once the error along the step direction falls under
            this fraction of the error at the reference change (thesis: 10 %).
        band_cm: convergence band half-width around the steady-state value. The thesis gives no
            number; a fixed 5 cm is chosen because its convergence times (0.3-1.2 s after
            rise, Table 7.6-7.7) follow overshoots of 7-22 cm on 1-2.5 m steps, which a band
            of 10 % of the step would already contain.
        steady_fraction: the steady state is the last fraction of the step window; the
            steady-state error is the mean absolute error there and the convergence band is
            centred on the mean position there ("converge to its steady state").
    """

    rise_fraction: float = bounded(0.1, 1e-3, 0.9)
    band_cm: float = bounded(5.0, 0.01, 100.0)
    steady_fraction: float = bounded(0.2, 0.01, 0.9)


@dataclasses.dataclass(frozen=True)
class StepEvent:
    """A reference step at ``t_start`` along ``axis`` from ``p_from`` to ``p_to``.

    The step window ends at ``t_end`` (the next reference change or the end of the run).
    """

    t_start: float
    t_end: float
    axis: Literal["x", "y", "z"]
    p_from: tuple[float, float, float]
    p_to: tuple[float, float, float]

    def __post_init__(self) -> None:
        if self.axis not in _AXES:
            raise MetricsError(f"step axis must be one of x, y, z, got {self.axis!r}")
        if not self.t_end > self.t_start:
            raise MetricsError(f"step t_end {self.t_end} must be after t_start {self.t_start}")
        object.__setattr__(self, "p_from", tuple(float(v) for v in self.p_from))
        object.__setattr__(self, "p_to", tuple(float(v) for v in self.p_to))
        if len(self.p_from) != 3 or len(self.p_to) != 3:
            raise MetricsError("step p_from and p_to need 3 coordinates each")


@dataclasses.dataclass(frozen=True)
class StepResult:
    """Step-response metrics; ``None`` where undefined (the target was never reached)."""

    rise_time_s: float | None
    overshoot_cm: float | None
    convergence_s: float | None
    steady_state_error_cm: float | None


def step_kind(step: StepEvent) -> str:
    """The step's kind: 'xy' for steps in x or y, 'z_up' or 'z_down' for altitude steps."""
    if step.axis in ("x", "y"):
        return "xy"
    return "z_up" if step.p_to[2] >= step.p_from[2] else "z_down"


def _first_crossing_below(t: np.ndarray, e: np.ndarray, level: float) -> float | None:
    """First time e(t) < level, linearly interpolated between samples."""
    below = np.nonzero(e < level)[0]
    if len(below) == 0:
        return None
    k = int(below[0])
    if k == 0:
        return float(t[0])
    e0, e1 = e[k - 1], e[k]
    u = (e0 - level) / (e0 - e1) if e0 != e1 else 1.0
    return float(t[k - 1] + u * (t[k] - t[k - 1]))


def step_response_metrics(
    t: np.ndarray,
    p_gt: np.ndarray,
    step: StepEvent,
    options: StepMetricsOptions | None = None,
) -> StepResult:
    """Rise time, overshoot, convergence time and steady-state error of one step.

    The error is taken along the step direction u = (p_to - p_from)/|p_to - p_from|:
    e(t) = (p_to - p(t)) . u, so e > 0 before the target and e < 0 past it.

    - rise time: from ``t_start`` until e first falls under ``rise_fraction`` e(t_start);
    - overshoot: the largest excursion past the target after the rise, max(-e), 0 if none, cm;
    - convergence: from the rise until the position along u stays within ``band_cm`` of its
      steady-state value for the rest of the window, s;
    - steady-state error: mean |e| over the last ``steady_fraction`` of the window, cm.

    Samples with NaN are ignored. Rise, overshoot and convergence are None when e never falls
    under the rise level within the window.
    """
    opt = options or StepMetricsOptions()
    tt = np.asarray(t, dtype=float)
    p = _as_points(p_gt, "p_gt")
    if tt.shape != (len(p),):
        raise MetricsError(f"t must have shape ({len(p)},), got {tt.shape}")
    d = np.subtract(step.p_to, step.p_from)
    length = float(np.linalg.norm(d))
    if length == 0.0:
        raise MetricsError("step p_to equals p_from; a step needs a non-zero displacement")
    u = d / length
    keep = (tt >= step.t_start) & (tt <= step.t_end) & np.all(np.isfinite(p), axis=1)
    tw, pw = tt[keep], p[keep]
    if len(tw) < 2:
        return StepResult(None, None, None, None)
    e = (np.asarray(step.p_to) - pw) @ u
    t_ss = step.t_end - opt.steady_fraction * (step.t_end - step.t_start)
    ss = tw >= t_ss
    steady_cm = float(np.mean(np.abs(e[ss]))) * 100.0 if np.any(ss) else None

    e0 = float(e[0])
    t_rise = _first_crossing_below(tw, e, opt.rise_fraction * e0) if e0 > 0 else None
    if t_rise is None:
        return StepResult(None, None, None, steady_cm)
    after = tw >= t_rise
    overshoot_cm = max(0.0, float(np.max(-e[after]))) * 100.0 if np.any(after) else 0.0

    conv = None
    if np.any(ss):
        e_ss = float(np.mean(e[ss]))
        outside = np.nonzero(after & (np.abs(e - e_ss) > opt.band_cm / 100.0))[0]
        if len(outside) == 0:
            conv = 0.0
        elif outside[-1] < len(tw) - 1:
            k = int(outside[-1])
            a0, a1 = abs(e[k] - e_ss), abs(e[k + 1] - e_ss)
            band = opt.band_cm / 100.0
            w = (a0 - band) / (a0 - a1) if a0 != a1 else 1.0
            conv = max(0.0, float(tw[k] + w * (tw[k + 1] - tw[k])) - t_rise)
    return StepResult(t_rise - step.t_start, overshoot_cm, conv, steady_cm)


def waypoint_metrics(
    t: np.ndarray,
    p_gt: np.ndarray,
    steps: Sequence[StepEvent],
    options: StepMetricsOptions | None = None,
) -> dict:
    """Mean step metrics per step kind, as in thesis Tables 7.6-7.8.

    Returns ``{"rise_time_s": {"xy","z_up","z_down"}, "overshoot_cm": {...},
    "convergence_s": {...}, "steady_state_cm": {...}, "count": {...}, "reached": {...}}``.
    Means skip steps whose value is None; a kind with no value is None. ``count`` is the
    number of steps of each kind, ``reached`` how many of them rose.
    """
    results: dict[str, list[StepResult]] = {k: [] for k in _STEP_KINDS}
    for s in steps:
        results[step_kind(s)].append(step_response_metrics(t, p_gt, s, options))
    fields = {
        "rise_time_s": "rise_time_s",
        "overshoot_cm": "overshoot_cm",
        "convergence_s": "convergence_s",
        "steady_state_cm": "steady_state_error_cm",
    }
    out: dict[str, dict] = {
        key: {k: _mean_or_none([getattr(r, attr) for r in results[k]]) for k in _STEP_KINDS}
        for key, attr in fields.items()
    }
    out["count"] = {k: len(results[k]) for k in _STEP_KINDS}
    out["reached"] = {k: sum(r.rise_time_s is not None for r in results[k]) for k in _STEP_KINDS}
    return to_jsonable(out)


# ----------------------------------------------------------------------------- ATE


def umeyama(
    src: np.ndarray, dst: np.ndarray, with_scale: bool = False
) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares similarity (Umeyama 1991) with dst ~ s R src + t.

    Args:
        src, dst: (N, 3) corresponding points, N >= 3 and not all collinear.
        with_scale: estimate s (Sim(3)); otherwise s = 1 (SE(3)).

    Returns:
        (R (3, 3) proper rotation, t (3,), s).
    """
    x = _as_points(src, "src")
    y = _as_points(dst, "dst")
    if x.shape != y.shape:
        raise MetricsError(f"src and dst must match, got {x.shape} and {y.shape}")
    if len(x) < 3:
        raise MetricsError(f"alignment needs at least 3 point pairs, got {len(x)}")
    mx, my = x.mean(axis=0), y.mean(axis=0)
    xc, yc = x - mx, y - my
    cov = yc.T @ xc / len(x)
    U, D, Vt = np.linalg.svd(cov)
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2, 2] = -1.0
    R = U @ S @ Vt
    if with_scale:
        var_x = float(np.mean(np.sum(xc**2, axis=1)))
        if var_x == 0.0:
            raise MetricsError("src points are all equal; scale is undefined")
        s = float(np.trace(np.diag(D) @ S) / var_x)
    else:
        s = 1.0
    t = my - s * R @ mx
    return R, t, s


def ate(
    gt: Trajectory,
    est: Trajectory,
    align: Literal["none", "se3", "sim3"] = "se3",
    max_dt: float = 0.02,
) -> dict:
    """Absolute trajectory error of the estimate's positions against ground truth.

    Poses are associated by nearest timestamp within ``max_dt`` (:func:`associate`), the
    estimate is aligned onto ground truth (``"se3"``: evo ``-a``; ``"sim3"``: evo ``-as``)
    and the translation error statistics are taken.

    Returns:
        ``{"rmse_cm", "max_cm", "mean_cm", "scale", "n"}``: ``scale`` is the Sim(3) scale
        (1.0 otherwise); all but ``n`` are None when too few poses match (fewer than 1, or
        fewer than 3 with alignment).
    """
    if align not in ("none", "se3", "sim3"):
        raise MetricsError(f"align must be 'none', 'se3' or 'sim3', got {align!r}")
    ia, ib = associate(gt, est, max_dt)
    n = len(ia)
    need = 1 if align == "none" else 3
    if n < need:
        return {"rmse_cm": None, "max_cm": None, "mean_cm": None, "scale": None, "n": n}
    p_gt, p_est = gt.p[ia], est.p[ib]
    s = 1.0
    if align != "none":
        R, t, s = umeyama(p_est, p_gt, with_scale=align == "sim3")
        p_est = s * p_est @ R.T + t
    err = np.linalg.norm(p_gt - p_est, axis=1) * 100.0
    out = {
        "rmse_cm": float(np.sqrt(np.mean(err**2))),
        "max_cm": float(np.max(err)),
        "mean_cm": float(np.mean(err)),
        "scale": float(s),
        "n": n,
    }
    return to_jsonable(out, ndigits=9)


def scale_error_pct(scale: float | None) -> float | None:
    """Scale error of the estimate in percent, from the Sim(3) scale s with gt ~ s est.

    An estimate that is 15 % too large (the thesis's barometric scale of 115 % of metric,
    sec. 7.3.1) has s = 1/1.15 and gives +15. None for a missing or non-positive scale.
    """
    if scale is None or not math.isfinite(scale) or scale <= 0:
        return None
    return to_jsonable((1.0 / scale - 1.0) * 100.0)


def frame_time_stats(ms: Sequence[float]) -> dict:
    """Median, 95th percentile and maximum of per-frame times in ms (None when empty)."""
    a = np.asarray(list(ms), dtype=float)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return {"p50": None, "p95": None, "max": None}
    p50, p95 = np.percentile(a, [50, 95])
    return to_jsonable({"p50": p50, "p95": p95, "max": a.max()}, ndigits=3)


def stability(
    p_gt: np.ndarray,
    room_lo: Sequence[float],
    room_hi: Sequence[float],
    crashed: bool = False,
    tilt_deg: np.ndarray | None = None,
    max_tilt_deg: float = 90.0,
) -> bool:
    """True when the flight did not crash, stayed inside the room box and never tipped over.

    ``tilt_deg`` (optional) is the tilt series; it must stay under ``max_tilt_deg``. NaN
    positions (vehicle lost) count as unstable.
    """
    p = _as_points(p_gt, "p_gt")
    if crashed or len(p) == 0 or not np.all(np.isfinite(p)):
        return False
    inside = np.all((p >= np.asarray(room_lo)) & (p <= np.asarray(room_hi)))
    if tilt_deg is not None and np.any(~(np.abs(np.asarray(tilt_deg)) < max_tilt_deg)):
        return False
    return bool(inside)
