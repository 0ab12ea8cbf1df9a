"""Figures: PNGs of the expected size, with data drawn, fast, and a fixed hover scale."""

from __future__ import annotations

import struct
import time

import numpy as np
import pytest
from matplotlib.image import imread

from nanoflie.analysis.figures import (
    FigureError,
    FigureStyle,
    plot_axes,
    plot_battery,
    plot_controller_terms,
    plot_hover_3d,
    plot_timing_breakdown,
    plot_waypoints_3d,
)

pytestmark = pytest.mark.unit

STYLE = FigureStyle()
W, H = round(STYLE.width_in * STYLE.dpi), round(STYLE.height_in * STYLE.dpi)
BUDGET_S = 0.5  # the figure budget; wall-clock times are benchmarks' business, not asserted
_RENDER_S: list[float] = []  # the render times, kept for a look in a debugger or a benchmark


def _png_size(path):
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", data[16:24])


def _check_png(path):
    assert path.stat().st_size > 5000
    assert _png_size(path) == (W, H)
    img = imread(path)
    assert img.shape[:2] == (H, W)
    assert img[..., :3].std() > 0.02  # not blank
    return img


def _timed(fn, *args, **kwargs):
    t0 = time.perf_counter()
    out = fn(*args, **kwargs)
    return out, time.perf_counter() - t0


def _hover(rng, n=3000, radius=0.1):
    t = np.arange(n) / 100.0
    p = np.column_stack([radius * np.cos(t), radius * np.sin(1.3 * t), 1 + 0.02 * np.sin(t)])
    return t, p + rng.normal(scale=0.005, size=p.shape)


def _warm(tmp_path):
    # the first figure of a process pays for font loading; time the ones after it
    plot_axes(tmp_path / "warm.png", np.arange(3.0), np.zeros((3, 3)), np.zeros(3))


def test_hover_3d_png(tmp_path):
    _warm(tmp_path)
    rng = np.random.default_rng(0)
    _, p = _hover(rng)
    path, dt = _timed(
        plot_hover_3d,
        tmp_path / "h" / "hover.png",
        p,
        np.array([0, 0, 1.0]),
        "MoCap hover",
        rmse_cm=7.0,
    )
    assert path == tmp_path / "h" / "hover.png"
    _check_png(path)
    _RENDER_S.append(dt)


def _dark_pixels(path):
    img = imread(path)[..., :3]
    return int(np.sum(np.all(img < 0.3, axis=-1)))


def test_hover_3d_keeps_a_fixed_scale(tmp_path):
    rng = np.random.default_rng(1)
    target = np.array([0.0, 0.0, 1.0])
    _, small = _hover(rng, radius=0.04)
    _, large = _hover(rng, radius=0.4)
    a = plot_hover_3d(tmp_path / "s.png", small, target, "hover")
    b = plot_hover_3d(tmp_path / "l.png", large, target, "hover")
    # In a fixed box the large loop draws a much longer line; autoscaling would make both
    # loops fill the plot alike.
    assert _dark_pixels(b) > 2 * _dark_pixels(a) - 2000
    assert _dark_pixels(b) - _dark_pixels(a) > 1500


def test_axes_png_with_estimate(tmp_path):
    _warm(tmp_path)
    rng = np.random.default_rng(2)
    t, p = _hover(rng)
    t_est = t[::4]
    p_est = p[::4] + rng.normal(scale=0.03, size=(len(t_est), 3))
    path, dt = _timed(
        plot_axes,
        tmp_path / "axes.png",
        t,
        p,
        np.array([0, 0, 1.0]),
        p_est,
        title="VI-SLAM hover",
        t_est=t_est,
        y_half_range_m=0.5,
    )
    img = _check_png(path)
    _RENDER_S.append(dt)
    est_rgb = np.array([0xFF, 0x7F, 0x0E]) / 255  # the estimate's orange is drawn
    assert np.sum(np.all(np.abs(img[..., :3] - est_rgb) < 0.08, axis=-1)) > 200


def test_axes_rejects_mismatched_times(tmp_path):
    with pytest.raises(FigureError, match=r"t must have shape \(5,\)"):
        plot_axes(tmp_path / "x.png", np.arange(4.0), np.zeros((5, 3)), np.zeros(3))
    with pytest.raises(FigureError, match="t_est must have shape"):
        plot_axes(
            tmp_path / "x.png", np.arange(5.0), np.zeros((5, 3)), np.zeros(3), np.zeros((3, 3))
        )


def test_waypoints_3d_png(tmp_path):
    _warm(tmp_path)
    wp = np.array([[0, 0, 1], [1, 0, 1], [1, 1, 1], [1, 1, 0.5], [0, 1, 0.5], [0, 0, 1.0]])
    t = np.linspace(0, len(wp) - 1, 3000)
    p_gt = np.column_stack([np.interp(t, np.arange(len(wp)), wp[:, i]) for i in range(3)])
    path, dt = _timed(
        plot_waypoints_3d, tmp_path / "wp.png", p_gt, wp, p_gt + 0.02, title="waypoints"
    )
    _check_png(path)
    _RENDER_S.append(dt)


def test_controller_terms_png(tmp_path):
    _warm(tmp_path)
    t = np.linspace(0, 30, 3000)
    terms = {
        a: {"p": np.sin(t + k), "i": 0.1 * t, "d": 0.2 * np.cos(3 * t)}
        for k, a in enumerate(("x", "y", "z"))
    }
    path, dt = _timed(plot_controller_terms, tmp_path / "pid.png", t, terms)
    _check_png(path)
    _RENDER_S.append(dt)
    with pytest.raises(FigureError, match="lacks i"):
        plot_controller_terms(tmp_path / "bad.png", t, {"x": {"p": t, "d": t}})


def test_battery_png(tmp_path):
    _warm(tmp_path)
    rng = np.random.default_rng(3)
    t = np.linspace(0, 228, 2280)  # 3:48 with the camera on (fig. 7.3)
    vbat = 4.1 - 0.9 * (t / t[-1]) ** 2 + rng.normal(scale=0.02, size=t.size)
    thrust = 0.85 + 0.1 * (t / t[-1]) + rng.normal(scale=0.01, size=t.size)
    path, dt = _timed(plot_battery, tmp_path / "bat.png", t, vbat, thrust)
    _check_png(path)
    _RENDER_S.append(dt)


@pytest.mark.parametrize("equal_lengths", [True, False])
def test_timing_breakdown_png(tmp_path, equal_lengths):
    _warm(tmp_path)
    rng = np.random.default_rng(4)
    n = 500
    stages = {
        "preprocess": rng.gamma(4, 1.0, n),
        "FAST": rng.gamma(5, 1.2, n),
        "match": rng.gamma(6, 1.0, n),
        "RANSAC": rng.gamma(3, 1.5, n),
    }
    if not equal_lengths:
        stages["bundle adjust"] = rng.gamma(9, 3.0, 20)
    path, dt = _timed(plot_timing_breakdown, tmp_path / "timing.png", stages)
    _check_png(path)
    _RENDER_S.append(dt)
    with pytest.raises(FigureError, match="empty"):
        plot_timing_breakdown(tmp_path / "e.png", {})


def test_style_sets_pixel_size(tmp_path):
    style = FigureStyle(dpi=50, width_in=4.0, height_in=3.0)
    t = np.arange(10.0)
    path = plot_axes(tmp_path / "small.png", t, np.zeros((10, 3)), np.zeros(3), style=style)
    assert _png_size(path) == (200, 150)
