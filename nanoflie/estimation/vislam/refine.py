"""Levenberg-Marquardt refinement of VI-SLAM poses on unit bearings (thesis sec. 4.1.9-4.1.10).

:func:`refine_relative_pose` polishes a two-view rotation and unit translation on the epipolar
residuals; :func:`refine_pose` polishes an absolute camera pose on the bearing residuals of
known landmarks (``method="scipy"`` runs ``scipy.optimize.least_squares`` as a reference).
Both are also importable from :mod:`nanoflie.estimation.vislam.geometry`, whose checks and
SO(3) helpers they use.
"""

from __future__ import annotations

from typing import Literal, NamedTuple

import numpy as np

from nanoflie.estimation.vislam.geometry import TINY, check_pairs, check_rotation, cross, so3_exp

__all__ = ["PoseRefinement", "RelativeRefinement", "refine_pose", "refine_relative_pose"]


def _huber_cost(e: np.ndarray, huber: float | None) -> tuple[float, np.ndarray]:
    """Mean (Huber) cost of the residual norms ``e``, and the IRLS weights."""
    if huber is None:
        return float(np.mean(e * e)), np.ones_like(e)
    rho = np.where(e <= huber, e * e, 2.0 * huber * e - huber * huber)
    return float(np.mean(rho)), np.where(e <= huber, 1.0, huber / np.maximum(e, TINY))


def _damped_step(H: np.ndarray, g: np.ndarray, mu: float, cost: float, trial):
    """One Levenberg-Marquardt step: raise the damping until ``trial(delta)`` lowers the cost.

    ``trial`` returns ``(cost, weights, state, tiny_step)``. Returns ``((cost, weights, state)
    or None, mu, done)``; ``done`` when the step or the gain is negligible, or the damping gave
    up.
    """
    while True:
        delta = -np.linalg.solve(H + mu * np.diag(np.diag(H)), g)
        cost_new, wts_new, state, tiny = trial(delta)
        if cost_new <= cost:
            done = bool(tiny) or cost - cost_new <= 1e-10 * cost
            return (cost_new, wts_new, state), max(mu * 0.1, 1e-10), done
        mu *= 10.0
        if mu > 1e6:
            return None, mu, True


def _is_singular(H: np.ndarray, rel: float) -> bool:
    """Whether the normal matrix is not finite or its eigenvalue spread exceeds ``1 / rel``."""
    ev = np.linalg.eigvalsh(H)
    return bool(not np.all(np.isfinite(ev)) or ev[0] <= rel * max(ev[-1], TINY))


# --- relative pose ------------------------------------------------------------------------------


class RelativeRefinement(NamedTuple):
    """Refined relative rotation, unit translation, mean squared residual, iterations run."""

    R_C1toC0: np.ndarray
    t_C1inC0: np.ndarray
    cost: float
    iterations: int


def _epipolar_residuals(b0: np.ndarray, b1: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Symmetric sine of the rays' distance from coplanarity with t, (N,)."""
    r1 = b1 @ R.T
    tr, tb = r1 @ t, b0 @ t
    den = np.sqrt(np.maximum(1.0 - 0.5 * (tr * tr + tb * tb), 0.0))  # |t x .| for unit t
    return cross(r1, b0) @ t / np.maximum(den, TINY)


def _tangent_basis(t: np.ndarray) -> np.ndarray:
    """Two unit vectors (3, 2) orthogonal to the unit ``t`` and to each other."""
    a = np.eye(3)[int(np.argmin(np.abs(t)))]
    u = cross(t, a)
    u /= np.linalg.norm(u)
    return np.stack([u, cross(t, u)], axis=1)


def _relative_step(R: np.ndarray, t: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(R Exp(d[:3]), t moved by d[3:] in its tangent plane and renormalised)``."""
    tn = t + _tangent_basis(t) @ d[3:]
    return R @ so3_exp(d[:3]), tn / np.linalg.norm(tn)


def _relative_jacobian(
    b0: np.ndarray, b1: np.ndarray, R: np.ndarray, t: np.ndarray, res: np.ndarray, h: float
) -> np.ndarray:
    """Forward-difference Jacobian (N, 5) of :func:`_epipolar_residuals` at (R, t)."""
    J = np.empty((res.size, 5))
    for k in range(5):
        Rk, tk = _relative_step(R, t, h * np.eye(5)[k])
        J[:, k] = (_epipolar_residuals(b0, b1, Rk, tk) - res) / h
    return J


def refine_relative_pose(
    b0: np.ndarray,
    b1: np.ndarray,
    R0: np.ndarray,
    t0: np.ndarray,
    iterations: int = 10,
    huber: float | None = None,
) -> RelativeRefinement | None:
    """Levenberg-Marquardt on R_C1toC0 (``R Exp(dtheta)``) and the unit t (2 tangent steps).

    Minimises the epipolar residuals of :func:`_epipolar_residuals` (numeric Jacobian);
    ``huber`` (rad) down-weights outliers. Give it pairs with parallax. None with fewer than
    5 pairs or a singular system (e.g. zero baseline).
    """
    b0, b1 = check_pairs(b0, b1, "b0", "b1")
    R = check_rotation(R0, "R0").copy()
    t = np.asarray(t0, dtype=np.float64).reshape(3)
    if b0.shape[0] < 5 or np.linalg.norm(t) < TINY:
        return None
    t = t / np.linalg.norm(t)

    def cost_of(res: np.ndarray) -> tuple[float, np.ndarray]:
        return _huber_cost(np.abs(res), huber)

    res = _epipolar_residuals(b0, b1, R, t)
    cost, wts = cost_of(res)
    mu, it, h = 1e-4, 0, 1e-7
    for it in range(1, iterations + 1):  # noqa: B007
        J = _relative_jacobian(b0, b1, R, t, res, h)
        Jw = J * wts[:, None]
        H, g = Jw.T @ J, Jw.T @ res
        if it == 1 and _is_singular(H, 1e-10):
            return None

        def trial(delta: np.ndarray, R: np.ndarray = R, t: np.ndarray = t):
            R_new, t_new = _relative_step(R, t, delta)
            res_new = _epipolar_residuals(b0, b1, R_new, t_new)
            return (*cost_of(res_new), (R_new, t_new, res_new), np.max(np.abs(delta)) < 1e-12)

        accepted, mu, done = _damped_step(H, g, mu, cost, trial)
        if accepted is not None:
            cost, wts, (R, t, res) = accepted
        if done:
            break
    u, _, vt = np.linalg.svd(R)
    return RelativeRefinement(u @ vt, t, cost, it)


# --- absolute pose ------------------------------------------------------------------------------


class PoseRefinement(NamedTuple):
    """Refined pose, final mean squared residual (rad^2, approx.) and iterations run."""

    R_CtoW: np.ndarray
    p_CinW: np.ndarray
    cost: float
    iterations: int


def _residuals(
    b_C: np.ndarray, p_W: np.ndarray, R: np.ndarray, p: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    x = (p_W - p) @ R  # R^T (p_W - p), (N, 3)
    r = np.linalg.norm(x, axis=1)
    bh = x / np.maximum(r, TINY)[:, None]
    return bh - b_C, x, r


def _refine_pose_scipy(
    b_C: np.ndarray,
    p_W: np.ndarray,
    R: np.ndarray,
    p: np.ndarray,
    iterations: int,
    huber: float | None,
) -> PoseRefinement | None:
    from scipy.optimize import least_squares

    def fun(v: np.ndarray) -> np.ndarray:
        return _residuals(b_C, p_W, R @ so3_exp(v[:3]), p + v[3:])[0].ravel()

    sol = least_squares(
        fun,
        np.zeros(6),
        method="trf",
        loss="linear" if huber is None else "huber",
        f_scale=1.0 if huber is None else huber,
        max_nfev=20 * iterations,
        x_scale="jac",
    )
    if not sol.success:
        return None
    R_out = R @ so3_exp(sol.x[:3])
    u, _, vt = np.linalg.svd(R_out)
    return PoseRefinement(u @ vt, p + sol.x[3:], float(2.0 * sol.cost / b_C.shape[0]), sol.nfev)


def _pose_jacobian_into(J: np.ndarray, x: np.ndarray, r: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Fill ``J`` (N, 3, 6) with the Jacobian of the bearing residuals; return it as (3N, 6).

    d bh / d theta = [bh]x (right perturbation); d bh / d p = -(I - bh bh^T) R^T / r.
    """
    bh = x / r[:, None]
    J[:, 0, 1], J[:, 0, 2], J[:, 1, 2] = -bh[:, 2], bh[:, 1], -bh[:, 0]
    J[:, 1, 0], J[:, 2, 0], J[:, 2, 1] = bh[:, 2], -bh[:, 1], bh[:, 0]
    J[:, :, 3:] = (bh[:, :, None] * (bh @ R.T)[:, None, :] - R.T[None]) / r[:, None, None]
    return J.reshape(-1, 6)


def refine_pose(
    b_C: np.ndarray,
    p_W: np.ndarray,
    R0: np.ndarray,
    p0: np.ndarray,
    iterations: int = 10,
    huber: float | None = None,
    method: Literal["lm", "scipy"] = "lm",
) -> PoseRefinement | None:
    """Levenberg-Marquardt on SE(3) (``R <- R Exp(dtheta)``, ``p <- p + dp``).

    The residual is ``b_hat - b`` (norm ``2 sin(alpha / 2)``); ``huber`` (rad) down-weights
    large ones. None with fewer than 3 usable pairs or a singular system. ``method="scipy"``
    runs ``scipy.optimize.least_squares`` (trf, Huber loss) on the same residual instead: a
    slower reference.
    """
    b_C, p_W = check_pairs(b_C, p_W, "b_C", "p_W")
    R = check_rotation(R0, "R0").copy()
    p = np.asarray(p0, dtype=np.float64).reshape(3).copy()
    res, x, rng_ = _residuals(b_C, p_W, R, p)
    keep = rng_ > 1e-9
    if np.count_nonzero(keep) < 3:
        return None
    b_C, p_W = b_C[keep], p_W[keep]
    if method == "scipy":
        return _refine_pose_scipy(b_C, p_W, R, p, iterations, huber)

    def cost_of(res: np.ndarray) -> tuple[float, np.ndarray]:
        return _huber_cost(np.linalg.norm(res, axis=1), huber)

    res, x, r = _residuals(b_C, p_W, R, p)
    cost, wts = cost_of(res)
    mu = 1e-4
    it = 0
    J = np.zeros((x.shape[0], 3, 6))
    for it in range(1, iterations + 1):  # noqa: B007
        J2 = _pose_jacobian_into(J, x, r, R)
        Jw = J2 * np.repeat(wts, 3)[:, None]
        H = Jw.T @ J2
        g = Jw.T @ res.reshape(-1)
        if it == 1 and _is_singular(H, 1e-12):
            return None

        def trial(delta: np.ndarray, R: np.ndarray = R, p: np.ndarray = p):
            R_new, p_new = R @ so3_exp(delta[:3]), p + delta[3:]
            res_new, x_new, r_new = _residuals(b_C, p_W, R_new, p_new)
            small = np.max(np.abs(delta)) < 1e-12 * (1.0 + float(np.max(np.abs(p))))
            return (*cost_of(res_new), (R_new, p_new, x_new, r_new, res_new), small)

        accepted, mu, done = _damped_step(H, g, mu, cost, trial)
        if accepted is not None:
            cost, wts, (R, p, x, r, res) = accepted
        if done:
            break
    u, _, vt = np.linalg.svd(R)
    return PoseRefinement(u @ vt, p, cost, it)
