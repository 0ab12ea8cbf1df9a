"""Windowed bundle adjustment on bearing errors, in a background thread.

Over the last ``window`` keyframes, the poses (all but the oldest ``fixed_keyframes``) and the
landmarks they observe are refined with ``scipy.optimize.least_squares`` (trf, Huber loss, an
analytic sparse Jacobian, or finite differences over ``jac_sparsity``). The residual of an
observation is the difference of unit vectors ``normalise(R_CtoS^T (p_L - p_C)) - f_C`` (about
the angle in rad); a prior ties each rotation to its starting value (the IMU-aided tracking
estimate) with ``rotation_prior_deg``.

:class:`BundleAdjuster` takes a snapshot of the window (a :class:`BaProblem`), solves it on its
own thread and hands back a :class:`BaResult`; the manager merges it under the map's lock, so
tracking never waits for it (except in ``deterministic`` mode, where the merge happens at a
fixed frame count after the submission so that simulated runs repeat bit for bit).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import csr_matrix
from scipy.spatial.transform import Rotation

from nanoflie.estimation.vislam.map import SlamMap
from nanoflie.estimation.vislam.options import OptimiserOptions


@dataclass
class BaProblem:
    kf_ids: list[int]
    n_fixed: int
    R0: np.ndarray  # (K, 3, 3) R_CtoS
    p0: np.ndarray  # (K, 3)
    lm_ids: list[int]
    X0: np.ndarray  # (L, 3)
    obs_kf: np.ndarray  # (M,) index into kf_ids
    obs_lm: np.ndarray  # (M,) index into lm_ids
    obs_f: np.ndarray  # (M, 3) bearings in C


@dataclass
class BaResult:
    kf_ids: list[int]
    R: np.ndarray
    p: np.ndarray
    lm_ids: list[int]
    X: np.ndarray
    error_deg: np.ndarray  # per landmark, the largest observation error after BA
    cost0: float
    cost: float
    wall_ms: float


def build_problem(smap: SlamMap, opts: OptimiserOptions) -> BaProblem | None:
    """Snapshot of the last ``window`` keyframes and their landmarks (under the map's lock)."""
    with smap.lock:
        kfs = smap.recent_keyframes(opts.window)
        if len(kfs) < 2:
            return None
        index = {kf.id: k for k, kf in enumerate(kfs)}
        lm_ids = [i for i in smap.local_landmarks(kfs)
                  if sum(k in index for k in smap.landmarks[i].observations)
                  >= opts.min_observations]
        if not lm_ids:
            return None
        lm_index = {i: n for n, i in enumerate(lm_ids)}
        ok, ol, of = [], [], []
        for i in lm_ids:
            for kf_id, feat in smap.landmarks[i].observations.items():
                k = index.get(kf_id)
                if k is not None:
                    ok.append(k)
                    ol.append(lm_index[i])
                    of.append(kfs[k].f_C[feat])
        return BaProblem(
            [kf.id for kf in kfs], min(opts.fixed_keyframes, len(kfs)),
            np.stack([kf.R_CtoS for kf in kfs]), np.stack([kf.p_CinS for kf in kfs]),
            lm_ids, np.stack([smap.landmarks[i].p_inS for i in lm_ids]),
            np.asarray(ok), np.asarray(ol), np.asarray(of),
        )


def _unpack(x: np.ndarray, prob: BaProblem):
    nk = len(prob.kf_ids) - prob.n_fixed
    pose = x[: 6 * nk].reshape(nk, 6)
    X = x[6 * nk :].reshape(-1, 3)
    R = prob.R0.copy()
    p = prob.p0.copy()
    if nk:
        R[prob.n_fixed :] = prob.R0[prob.n_fixed :] @ Rotation.from_rotvec(pose[:, :3]).as_matrix()
        p[prob.n_fixed :] = pose[:, 3:]
    return R, p, X, pose[:, :3]


def _bearing_residuals(R, p, X, prob: BaProblem) -> np.ndarray:
    d = X[prob.obs_lm] - p[prob.obs_kf]
    x_C = np.einsum("mji,mj->mi", R[prob.obs_kf], d)  # R^T d
    x_C /= np.maximum(np.linalg.norm(x_C, axis=1, keepdims=True), 1e-12)
    return x_C - prob.obs_f


def solve(prob: BaProblem, opts: OptimiserOptions) -> BaResult:
    """Run the least-squares problem; returns the refined window."""
    wall0 = time.perf_counter()
    nk = len(prob.kf_ids) - prob.n_fixed
    x0 = np.concatenate([np.concatenate([np.zeros((nk, 3)), prob.p0[prob.n_fixed :]], 1).ravel(),
                         prob.X0.ravel()])
    w_rot = 1.0 / np.radians(opts.rotation_prior_deg)

    def fun(x: np.ndarray) -> np.ndarray:
        R, p, X, rv = _unpack(x, prob)
        return np.concatenate([_bearing_residuals(R, p, X, prob).ravel(), (w_rot * rv).ravel()])

    m = len(prob.obs_kf)
    n_res = 3 * m + 3 * nk
    free = prob.obs_kf >= prob.n_fixed
    obs_rows = np.arange(3 * m).reshape(m, 3)
    kcol = 6 * (prob.obs_kf - prob.n_fixed)
    lcol = 6 * nk + 3 * prob.obs_lm
    # block pattern per observation: rows (3) x [rotation (3), position (3) if free, point (3)]
    r_pose = np.repeat(obs_rows[free], 6, axis=1).ravel()
    c_pose = (kcol[free, None, None] + np.arange(6)[None, None, :]).repeat(3, axis=1).ravel()
    r_pt = np.repeat(obs_rows, 3, axis=1).ravel()
    c_pt = (lcol[:, None, None] + np.arange(3)[None, None, :]).repeat(3, axis=1).ravel()
    r_pr = 3 * m + np.arange(3 * nk)
    c_pr = (6 * np.arange(nk)[:, None] + np.arange(3)[None]).ravel()
    rows = np.concatenate([r_pose, r_pt, r_pr])
    cols = np.concatenate([c_pose, c_pt, c_pr])

    def jac(x: np.ndarray) -> csr_matrix:
        R, p, X, _ = _unpack(x, prob)
        Rk = R[prob.obs_kf]
        d = X[prob.obs_lm] - p[prob.obs_kf]
        xc = np.einsum("mji,mj->mi", Rk, d)
        r = np.maximum(np.linalg.norm(xc, axis=1), 1e-12)
        nvec = xc / r[:, None]
        P = (np.eye(3)[None] - nvec[:, :, None] * nvec[:, None, :]) / r[:, None, None]
        PRt = P @ Rk.transpose(0, 2, 1)  # d n / d X
        skew = np.zeros((m, 3, 3))
        skew[:, 0, 1], skew[:, 0, 2], skew[:, 1, 2] = -xc[:, 2], xc[:, 1], -xc[:, 0]
        skew -= skew.transpose(0, 2, 1)
        J_rot = P @ skew  # d n / d w for R = R0 Exp(w), at small w
        J_pose = np.concatenate([J_rot, -PRt], axis=2)[free]  # (F, 3, 6)
        data = np.concatenate([J_pose.ravel(), PRt.ravel(), np.full(3 * nk, w_rot)])
        return csr_matrix((data, (rows, cols)), shape=(n_res, len(x0)))

    f0 = fun(x0)
    if opts.jacobian == "analytic":
        kw: dict = {"jac": jac}
    else:  # finite differences over the sparsity pattern
        pattern = csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n_res, len(x0)))
        kw = {"jac_sparsity": pattern}
    sol = least_squares(fun, x0, method="trf", loss="huber", tr_solver="lsmr",
                        f_scale=np.radians(opts.huber_deg), max_nfev=opts.max_nfev,
                        x_scale="jac", **kw)
    R, p, X, _ = _unpack(sol.x, prob)
    res = np.linalg.norm(_bearing_residuals(R, p, X, prob), axis=1)
    err = np.zeros(len(prob.lm_ids))
    np.maximum.at(err, prob.obs_lm, np.degrees(2.0 * np.arcsin(np.minimum(res / 2.0, 1.0))))
    return BaResult(prob.kf_ids, R, p, prob.lm_ids, X, err, float(0.5 * f0 @ f0),
                    float(sol.cost), (time.perf_counter() - wall0) * 1e3)


def merge(smap: SlamMap, result: BaResult, max_error_deg: float) -> int:
    """Write a result back into the map (what still exists); cull bad landmarks. -> culled."""
    culled = 0
    with smap.lock:
        for k, kf_id in enumerate(result.kf_ids):
            kf = smap.keyframes.get(kf_id)
            if kf is not None:
                kf.R_CtoS = result.R[k]
                kf.p_CinS = result.p[k]
        for n, lm_id in enumerate(result.lm_ids):
            lm = smap.landmarks.get(lm_id)
            if lm is None:
                continue
            if result.error_deg[n] > max_error_deg:
                smap.remove_landmark(lm_id)
                culled += 1
            else:
                lm.p_inS = result.X[n]
        smap.culled += culled
    return culled


class BundleAdjuster:
    """Runs :func:`solve` off the tracking thread; one problem at a time."""

    def __init__(self, options: OptimiserOptions | None = None):
        self.options = options or OptimiserOptions()
        self._thread: threading.Thread | None = None
        self._result: BaResult | None = None
        self._error: BaseException | None = None
        self.frames_since_submit = 0
        self.runs = 0
        self.wall_ms: list[float] = []

    @property
    def busy(self) -> bool:
        return self._thread is not None

    def submit(self, prob: BaProblem) -> None:
        if self.busy:
            raise RuntimeError("a bundle adjustment is still running; poll() it first")
        self.frames_since_submit = 0
        if self.options.mode == "inline":
            self._result = solve(prob, self.options)
            self._thread = None
            return

        def work() -> None:
            try:
                self._result = solve(prob, self.options)
            except BaseException as exc:  # handed to the caller in poll()
                self._error = exc

        self._thread = threading.Thread(target=work, name="vislam-ba", daemon=True)
        self._thread.start()

    def poll(self) -> BaResult | None:
        """Called once per frame: the finished result to merge now, if any."""
        self.frames_since_submit += 1
        if self._thread is not None:
            must_wait = (self.options.mode == "deterministic"
                         and self.frames_since_submit >= self.options.merge_after_frames)
            if not must_wait and self._thread.is_alive():
                return None
            if self.options.mode == "deterministic" and not must_wait:
                return None
            self._thread.join()
            self._thread = None
        if self._error is not None:
            err, self._error = self._error, None
            raise err
        out, self._result = self._result, None
        if out is not None:
            self.runs += 1
            self.wall_ms.append(out.wall_ms)
        return out

    def close(self) -> None:
        if self._thread is not None:
            self._thread.join()
            self._thread = None
