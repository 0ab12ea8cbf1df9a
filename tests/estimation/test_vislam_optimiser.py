"""Windowed bundle adjustment: the analytic Jacobian, convergence, the background thread."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from nanoflie.estimation.vislam.map import SlamMap
from nanoflie.estimation.vislam.optimiser import BundleAdjuster, build_problem, merge, solve
from nanoflie.estimation.vislam.options import OptimiserOptions

pytestmark = pytest.mark.unit


def _world(rng: np.random.Generator, noise_m: float):
    """Five cameras along x looking at +y, 200 points 2-4 m away; the map perturbed."""
    smap = SlamMap()
    X_true = np.column_stack([rng.uniform(-2, 2, 200), rng.uniform(2, 4, 200),
                              rng.uniform(-1, 1, 200)])
    R_CtoS = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])  # z_C = +y_S
    lms = [smap.add_landmark(x + rng.normal(0, noise_m, 3), np.zeros(32, np.uint8))
           for x in X_true]
    poses = []
    for k in range(5):
        c = np.array([0.25 * k, 0.0, 0.05 * k])
        R = R_CtoS @ Rotation.from_rotvec(rng.normal(0, 0.003, 3)).as_matrix()
        d = (X_true - c) @ R_CtoS
        f = d / np.linalg.norm(d, axis=1, keepdims=True)
        p_err = c + (rng.normal(0, noise_m, 3) if k >= 2 else 0.0)
        kf = smap.add_keyframe(0.1 * k, R if k >= 2 else R_CtoS, p_err, np.zeros((200, 2)), f,
                               np.zeros((200, 32), np.uint8))
        for i, lm in enumerate(lms):
            smap.associate(kf, i, lm.id)
        poses.append(c)
    return smap, X_true, np.array(poses)


def test_analytic_jacobian_matches_finite_differences() -> None:
    rng = np.random.default_rng(0)
    smap, X_true, _ = _world(rng, 0.02)
    opts = OptimiserOptions(max_nfev=30)
    prob = build_problem(smap, opts)
    fd = solve(prob, dataclasses.replace(opts, jacobian="sparse_fd"))
    an = solve(prob, opts)
    assert an.cost < 0.05 * an.cost0
    np.testing.assert_allclose(an.X, fd.X, atol=2e-3)
    np.testing.assert_allclose(an.p, fd.p, atol=2e-3)


def test_bundle_adjustment_reduces_map_error_and_merges() -> None:
    rng = np.random.default_rng(1)
    smap, X_true, c_true = _world(rng, 0.03)
    before = np.mean([np.linalg.norm(lm.p_inS - X_true[lm.id]) for lm in smap.landmarks.values()])
    ba = BundleAdjuster(OptimiserOptions(mode="thread", max_nfev=30))
    ba.submit(build_problem(smap, ba.options))
    assert ba.busy
    ba.close()  # waits for the thread; the result stays for poll()
    result = ba.poll()
    assert result is not None and result.cost < result.cost0
    merge(smap, result, max_error_deg=1.0)
    after = np.mean([np.linalg.norm(lm.p_inS - X_true[lm.id]) for lm in smap.landmarks.values()])
    assert after < 0.4 * before
    p = np.array([smap.keyframes[k].p_CinS for k in sorted(smap.keyframes)])
    assert np.max(np.linalg.norm(p - c_true, axis=1)) < 0.03
