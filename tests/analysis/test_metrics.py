"""Known-answer tests for hover, step-response and ATE metrics."""

from __future__ import annotations

import copy
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq

from nanoflie.analysis.metrics import (
    MetricsError,
    StepEvent,
    StepMetricsOptions,
    ate,
    frame_time_stats,
    hover_metrics,
    scale_error_pct,
    stability,
    step_kind,
    step_response_metrics,
    to_jsonable,
    umeyama,
    waypoint_metrics,
)
from nanoflie.analysis.trajectory import Trajectory, write_tum

pytestmark = pytest.mark.unit

DT = 1e-3


# ----------------------------------------------------------------------------- hover


def test_hover_rmse_and_max_of_known_signal():
    a, c = 0.08, 0.03  # 8 cm sine in x, 3 cm offset in y
    t = np.arange(0, 10, DT)  # 10 whole periods
    p_ref = np.array([0.0, 0.0, 1.0])
    p_gt = np.column_stack([a * np.sin(2 * np.pi * t), np.full_like(t, c), np.ones_like(t)])
    m = hover_metrics(p_ref, p_gt)
    assert m["rmse_cm"]["x"] == pytest.approx(100 * a / math.sqrt(2), rel=1e-6)
    assert m["rmse_cm"]["y"] == pytest.approx(100 * c, rel=1e-9)
    assert m["rmse_cm"]["z"] == pytest.approx(0.0, abs=1e-9)
    assert m["rmse_cm"]["xyz"] == pytest.approx(100 * math.sqrt(a**2 / 2 + c**2), rel=1e-6)
    assert m["max_cm"]["x"] == pytest.approx(100 * a, rel=1e-6)
    assert m["max_cm"]["xyz"] == pytest.approx(100 * math.hypot(a, c), rel=1e-6)
    assert m["n"] == len(t)
    json.dumps(m, allow_nan=False)


def test_hover_accepts_reference_series_and_skips_nan_rows():
    rng = np.random.default_rng(1)
    p_ref = rng.normal(size=(200, 3))
    err = rng.normal(scale=0.05, size=(200, 3))
    p_gt = p_ref + err
    p_gt_nan = p_gt.copy()
    p_gt_nan[::7] = np.nan
    m = hover_metrics(p_ref, p_gt_nan)
    keep = np.ones(200, bool)
    keep[::7] = False
    assert m["rmse_cm"]["z"] == pytest.approx(100 * np.sqrt(np.mean(err[keep, 2] ** 2)), rel=1e-6)
    assert m["n"] == keep.sum()
    with pytest.raises(MetricsError, match="p_ref must have shape"):
        hover_metrics(p_ref[:10], p_gt)


# ----------------------------------------------------------------------------- steps


def _first_order(t, tau, final=1.0):
    return final * (1.0 - np.exp(-t / tau))


def _second_order(t, zeta, wn):
    wd = wn * math.sqrt(1 - zeta**2)
    return 1.0 - np.exp(-zeta * wn * t) * (
        np.cos(wd * t) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * t)
    )


def _x_step_samples(y, t, t0=0.0, length=1.0):
    """Response y(t) (0 to 1) as an x step of ``length`` m starting at t0, at z = 1 m."""
    p = np.column_stack([length * y, np.full_like(t, 0.2), np.ones_like(t)])
    t_all = t + t0
    step = StepEvent(t0, t0 + t[-1], "x", (0.0, 0.2, 1.0), (length, 0.2, 1.0))
    return t_all, p, step


def test_first_order_step_known_answers():
    tau = 0.4
    t = np.arange(0, 20 * tau, DT)
    tt, p, step = _x_step_samples(_first_order(t, tau), t, t0=3.0)
    r = step_response_metrics(tt, p, step)
    assert r.rise_time_s == pytest.approx(tau * math.log(10), abs=1e-6)
    assert r.overshoot_cm == 0.0
    # 5 cm band on a 1 m step: |e| = 0.05 at tau ln 20, i.e. tau ln 2 after the rise.
    assert r.convergence_s == pytest.approx(tau * math.log(2), abs=1e-5)
    assert r.steady_state_error_cm == pytest.approx(0.0, abs=1e-4)


def test_first_order_half_metre_step_is_converged_at_rise():
    tau = 0.3
    t = np.arange(0, 20 * tau, DT)
    tt, p, step = _x_step_samples(_first_order(t, tau), t, length=0.5)
    r = step_response_metrics(tt, p, step)
    assert r.rise_time_s == pytest.approx(tau * math.log(10), abs=1e-6)
    assert r.convergence_s == 0.0  # 10 % of 0.5 m is the 5 cm band


@pytest.mark.parametrize(("zeta", "wn"), [(0.2, 3.0), (0.45, 5.0), (0.7, 2.0)])
def test_second_order_step_known_answers(zeta, wn):
    t = np.arange(0, 20.0, DT)  # long enough for the steady state to be the target
    tt, p, step = _x_step_samples(_second_order(t, zeta, wn), t, t0=1.0)
    r = step_response_metrics(tt, p, step)
    wd = wn * math.sqrt(1 - zeta**2)
    t_peak = math.pi / wd

    def err(x):
        return 1.0 - float(_second_order(np.array([x]), zeta, wn)[0])

    rise = brentq(lambda x: err(x) - 0.1, 1e-9, t_peak)
    overshoot = math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2))
    # Last time |e| leaves the 5 cm band: scan the analytic response, refine with brentq.
    dense = np.arange(0, 20.0, 1e-4)
    out = np.nonzero(np.abs(1.0 - _second_order(dense, zeta, wn)) > 0.05)[0][-1]
    settle = brentq(lambda x: abs(err(x)) - 0.05, dense[out], dense[out + 1])
    assert r.rise_time_s == pytest.approx(rise, abs=1e-5)
    assert r.overshoot_cm == pytest.approx(100 * overshoot, rel=1e-4)
    assert r.convergence_s == pytest.approx(settle - rise, abs=1e-4)
    assert r.steady_state_error_cm == pytest.approx(0.0, abs=1e-2)


def test_descending_step_mirrors_ascending_one():
    zeta, wn = 0.3, 4.0
    t = np.arange(0, 8.0, DT)
    y = _second_order(t, zeta, wn)
    up = StepEvent(0.0, t[-1], "z", (0, 0, 0.5), (0, 0, 1.0))
    down = StepEvent(0.0, t[-1], "z", (0, 0, 1.0), (0, 0, 0.5))
    p_up = np.column_stack([0 * t, 0 * t, 0.5 + 0.5 * y])
    p_down = np.column_stack([0 * t, 0 * t, 1.0 - 0.5 * y])
    r_up = step_response_metrics(t, p_up, up)
    r_down = step_response_metrics(t, p_down, down)
    assert step_kind(up) == "z_up" and step_kind(down) == "z_down"
    assert r_down.rise_time_s == pytest.approx(r_up.rise_time_s, abs=1e-9)
    assert r_down.overshoot_cm == pytest.approx(r_up.overshoot_cm, abs=1e-9)
    assert r_up.overshoot_cm == pytest.approx(
        50 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2)), rel=1e-4
    )


def test_steady_state_error_of_a_biased_response():
    # A PD loop that settles 3 cm short (thesis fig. 5.4).
    tau = 0.25
    t = np.arange(0, 6.0, DT)
    tt, p, step = _x_step_samples(_first_order(t, tau, final=0.97), t)
    r = step_response_metrics(tt, p, step)
    assert r.steady_state_error_cm == pytest.approx(3.0, abs=1e-3)
    # rise when 0.97 (1 - e^-t/tau) = 0.9
    assert r.rise_time_s == pytest.approx(-tau * math.log(1 - 0.9 / 0.97), abs=1e-6)


def test_unreached_step_gives_none_and_null_json():
    tau = 0.5
    t = np.arange(0, 5.0, DT)
    tt, p, step = _x_step_samples(_first_order(t, tau, final=0.5), t)
    r = step_response_metrics(tt, p, step)
    assert r.rise_time_s is None and r.overshoot_cm is None and r.convergence_s is None
    assert r.steady_state_error_cm == pytest.approx(50.0, abs=0.1)
    assert json.loads(json.dumps(to_jsonable(r)))["rise_time_s"] is None


def test_step_metrics_ignore_nan_samples():
    tau = 0.4
    t = np.arange(0, 8.0, DT)
    tt, p, step = _x_step_samples(_first_order(t, tau), t)
    p_nan = p.copy()
    p_nan[1000:1100] = np.nan  # a dropout well before the rise time
    r = step_response_metrics(tt, p_nan, step)
    assert r.rise_time_s == pytest.approx(tau * math.log(10), abs=1e-6)


def test_options_change_the_band():
    tau = 0.4
    t = np.arange(0, 8.0, DT)
    tt, p, step = _x_step_samples(_first_order(t, tau), t)
    r = step_response_metrics(tt, p, step, StepMetricsOptions(band_cm=1.0))
    assert r.convergence_s == pytest.approx(tau * math.log(10), abs=1e-5)  # ln 100 - ln 10


def test_waypoint_metrics_aggregates_per_kind():
    taus = {"x": 0.3, "y": 0.5, "z_up": 0.4}
    segments, steps, t0 = [], [], 0.0
    p0 = np.array([0.0, 0.0, 1.0])
    plan = [("x", (1.0, 0.0, 0.0)), ("y", (0.0, 1.0, 0.0)), ("z", (0.0, 0.0, 0.5))]
    for axis, d in plan:
        tau = taus["z_up" if axis == "z" else axis]
        t = np.arange(0, 4.0, DT)
        p1 = p0 + np.asarray(d)
        y = _first_order(t, tau)[:, None]
        segments.append((t + t0, p0 + y * (p1 - p0)))
        steps.append(StepEvent(t0, t0 + t[-1], axis, tuple(p0), tuple(p1)))
        p0, t0 = p1, t0 + 4.0
    tt = np.concatenate([s[0] for s in segments])
    pp = np.concatenate([s[1] for s in segments])
    m = waypoint_metrics(tt, pp, steps)
    assert m["count"] == {"xy": 2, "z_up": 1, "z_down": 0}
    assert m["rise_time_s"]["xy"] == pytest.approx((0.3 + 0.5) / 2 * math.log(10), abs=1e-5)
    assert m["rise_time_s"]["z_up"] == pytest.approx(0.4 * math.log(10), abs=1e-5)
    assert m["rise_time_s"]["z_down"] is None
    assert m["overshoot_cm"]["xy"] == 0.0
    assert set(m) >= {"rise_time_s", "overshoot_cm", "convergence_s", "steady_state_cm", "count"}
    json.dumps(m, allow_nan=False)


def test_step_event_validation():
    with pytest.raises(MetricsError, match="axis must be one of"):
        StepEvent(0, 1, "w", (0, 0, 0), (1, 0, 0))
    with pytest.raises(MetricsError, match="after t_start"):
        StepEvent(1, 1, "x", (0, 0, 0), (1, 0, 0))


# ----------------------------------------------------------------------------- Umeyama, ATE


def _random_rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), with_scale=st.booleans())
def test_umeyama_recovers_known_similarity(seed, with_scale):
    rng = np.random.default_rng(seed)
    R, t = _random_rotation(rng), rng.normal(scale=3, size=3)
    s = float(rng.uniform(0.2, 5.0)) if with_scale else 1.0
    src = rng.normal(size=(int(rng.integers(3, 50)), 3))
    dst = s * src @ R.T + t
    R_e, t_e, s_e = umeyama(src, dst, with_scale)
    np.testing.assert_allclose(R_e, R, atol=1e-9)
    np.testing.assert_allclose(t_e, t, atol=1e-8)
    assert s_e == pytest.approx(s, rel=1e-9)
    assert np.linalg.det(R_e) == pytest.approx(1.0)


def test_umeyama_never_returns_a_reflection():
    rng = np.random.default_rng(3)
    src = rng.normal(size=(30, 3))
    dst = src * np.array([1.0, 1.0, -1.0])  # a mirror image
    R, _, _ = umeyama(src, dst)
    assert np.linalg.det(R) == pytest.approx(1.0)


def _circuit(rng, n, rate, t0=0.0):
    t = t0 + np.arange(n) / rate
    p = np.column_stack([np.cos(0.5 * t), np.sin(0.7 * t), 1.0 + 0.3 * np.sin(0.3 * t)])
    yaw = 0.2 * t
    q = np.column_stack([np.cos(yaw / 2), 0 * t, 0 * t, np.sin(yaw / 2)])
    return Trajectory(t, p, q)


def _distorted_estimate(rng, gt_fine, scale):
    """A 30 Hz estimate with timing jitter, 4 cm noise, in a frame rotated, shifted, scaled."""
    est_t = np.arange(gt_fine.t[0] + 0.1, gt_fine.t[-1] - 0.1, 1 / 30)
    est_t = est_t + rng.normal(scale=0.003, size=len(est_t)).clip(-0.009, 0.009)
    idx = np.searchsorted(gt_fine.t, est_t).clip(0, len(gt_fine) - 1)
    R, t = _random_rotation(rng), rng.normal(size=3)
    p = (gt_fine.p[idx] + rng.normal(scale=0.04, size=(len(idx), 3))) @ R.T * scale + t
    return Trajectory(est_t, p, gt_fine.q_wxyz[idx])


def test_ate_sim3_recovers_scale_and_noise():
    rng = np.random.default_rng(7)
    gt = _circuit(rng, 3000, 100.0)
    est = _distorted_estimate(rng, gt, scale=1.15)  # estimate 15 % too large
    res = ate(gt, est, "sim3")
    assert res["n"] > 800
    assert scale_error_pct(res["scale"]) == pytest.approx(15.0, abs=1.0)
    # 4 cm per axis of noise: the 3-D RMSE is about 4 sqrt(3) cm, a little more for timing
    assert 6.0 < res["rmse_cm"] < 8.5
    assert ate(gt, est, "se3")["rmse_cm"] > res["rmse_cm"]


@pytest.mark.parametrize("align", ["none", "se3", "sim3"])
def test_ate_matches_evo(tmp_path, align):
    pytest.importorskip("evo")
    from evo.core import metrics as evo_metrics
    from evo.core import sync
    from evo.main_ape import ape
    from evo.tools import file_interface

    rng = np.random.default_rng(11)
    gt = _circuit(rng, 2000, 100.0)
    est = _distorted_estimate(rng, gt, scale=0.8)
    if align == "none":
        # already in the ground-truth frame: 2 cm noise only
        near = gt.p[np.searchsorted(gt.t, est.t).clip(0, len(gt) - 1)]
        est = Trajectory(est.t, near + rng.normal(scale=0.02, size=est.p.shape), est.q_wxyz)
    write_tum(tmp_path / "gt.tum", gt)
    write_tum(tmp_path / "est.tum", est)
    ref = file_interface.read_tum_trajectory_file(str(tmp_path / "gt.tum"))
    e = file_interface.read_tum_trajectory_file(str(tmp_path / "est.tum"))
    ref, e = sync.associate_trajectories(ref, e, max_diff=0.02)
    result = ape(
        copy.deepcopy(ref),
        copy.deepcopy(e),
        evo_metrics.PoseRelation.translation_part,
        align=align != "none",
        correct_scale=align == "sim3",
    )
    ours = ate(gt, est, align, max_dt=0.02)
    assert ours["n"] == ref.num_poses
    assert ours["rmse_cm"] / 100 == pytest.approx(result.stats["rmse"], abs=1e-6)
    assert ours["max_cm"] / 100 == pytest.approx(result.stats["max"], abs=1e-6)
    assert ours["mean_cm"] / 100 == pytest.approx(result.stats["mean"], abs=1e-6)


def test_ate_with_too_few_matches_is_null():
    gt = Trajectory([0.0, 1.0], np.zeros((2, 3)), np.tile([1.0, 0, 0, 0], (2, 1)))
    est = Trajectory([5.0], np.zeros((1, 3)), [[1.0, 0, 0, 0]])
    res = ate(gt, est, "se3")
    assert res["n"] == 0 and res["rmse_cm"] is None
    with pytest.raises(MetricsError, match="align must be"):
        ate(gt, est, "affine")


# ----------------------------------------------------------------------------- misc


def test_scale_error_pct():
    assert scale_error_pct(1 / 1.15) == pytest.approx(15.0)
    assert scale_error_pct(1.25) == pytest.approx(-20.0)
    assert scale_error_pct(None) is None and scale_error_pct(0.0) is None


def test_frame_time_stats_known_answer():
    ms = list(range(1, 101))
    assert frame_time_stats(ms) == {"p50": 50.5, "p95": 95.05, "max": 100.0}
    assert frame_time_stats([]) == {"p50": None, "p95": None, "max": None}


def test_to_jsonable_converts_numpy_and_nan():
    obj = {
        "a": np.float32(1.23456789),
        "b": np.arange(3),
        "c": (np.nan, np.bool_(True)),
        3: np.int64(4),
    }
    out = to_jsonable(obj, ndigits=3)
    assert out == {"a": 1.235, "b": [0, 1, 2], "c": [None, True], "3": 4}
    assert type(out["b"][0]) is int
    json.dumps(out, allow_nan=False)
    with pytest.raises(MetricsError, match="cannot convert"):
        to_jsonable({"x": object()})


def test_stability():
    lo, hi = (-2, -2, 0), (2, 2, 3)
    p = np.array([[0, 0, 1.0], [0.5, 0, 1.2]])
    assert stability(p, lo, hi)
    assert not stability(p, lo, hi, crashed=True)
    assert not stability(np.vstack([p, [[0, 0, 3.5]]]), lo, hi)
    assert not stability(p, lo, hi, tilt_deg=np.array([5.0, 95.0]))
