"""Metric scale from the IMU (``scale.method: imu``): the alignment's schedule in the SLAM.

The first map is built at a provisional scale (``scale.fallback``); from then on the tracked
poses are kept as nodes (at least ``imu_node_dt_s`` apart, the first map's two keyframes
first). Once they span ``imu_window_s`` the visual-inertial alignment
(:func:`~nanoflie.estimation.vislam.inertial.align_visual_inertial`) is tried, and again every
``imu_retry_s`` until it gives a scale whose standard deviation is under ``imu_max_rel_std``
of itself. The manager then rescales the map by the ratio and, with ``imu_hold_poses``,
starts handing out poses only then: every pose it gives is at the IMU's scale. After
``imu_max_wait_s`` without an observable scale it gives up and keeps the provisional one
(``method`` reads ``<fallback> (imu not observable)``).

With ``gravity_known=False`` (a raw IMU, ``SlamOptions.rotation: gyro``) a try first fits the
gyro bias to the nodes' tracked rotations, then solves the alignment with the gravity direction
unknown (vislam/motion_start.py); an accepted try also gives the rotation that makes S gravity
aligned. Either way a try hands back a :class:`Realignment`.

After the scale is accepted, a monocular map still drifts in scale (on EuRoC MH_01's hand-held
start by 10-20 % over 5 s). With ``imu_refine_s`` > 0 the alignment is solved again every
``imu_refine_s`` over the nodes of the last ``imu_window_s`` (gravity known now, the gyro bias
fixed), and an observable factor rescales the map about the current camera
(:meth:`InertialScale.try_refine`): the IMU keeps holding the scale of the local map.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nanoflie.estimation.vislam.imu_init import standstill
from nanoflie.estimation.vislam.inertial import (
    AlignmentResult,
    AlignNode,
    ImuBuffer,
    align_visual_inertial,
    gyro_parallax_deg,
    preintegrate,
)
from nanoflie.estimation.vislam.motion_start import (
    AlignWeights,
    GravityAlignment,
    align_with_gravity,
    gravity_rotation,
    gyro_bias_from_rotations,
)


@dataclass(frozen=True)
class Realignment:
    """What a try gives: the factor for the map (None: not yet), the rotation that makes S
    gravity aligned (identity with gravity known) and the gyro bias to use from now on."""

    scale: float | None
    R_fix: np.ndarray
    gyro_bias: np.ndarray


def first_map_parallax_deg(buf: ImuBuffer, res, gyro_bias: np.ndarray,
                           R_CtoB: np.ndarray) -> float | None:
    """A candidate first map's (tracker.InitResult) median parallax after de-rotating by the
    gyro between its two frames; None when the IMU does not cover them."""
    if not buf.covers(res.ref.t, res.cur.t):
        return None
    dR = preintegrate(buf, res.ref.t, res.cur.t, gyro_bias).dR
    return gyro_parallax_deg(res.ref.feats.f_C[res.i_ref], res.cur.feats.f_C[res.i_cur], dR,
                             R_CtoB)


def rest_before(buf: ImuBuffer, t: float, span_s: float = 0.5) -> bool:
    """Whether the IMU stood still over the ``span_s`` before ``t`` (imu_init's test)."""
    ts = np.asarray(buf.t)
    sel = (ts >= t - span_s) & (ts <= t + 0.02)
    if np.count_nonzero(sel) < 5:
        return False
    g = np.asarray(buf.gyro)[sel]
    a = np.asarray(buf.acc)[sel]
    return bool(standstill(ts[sel], g, a).all())


class InertialScale:
    """Nodes, tries and the outcome of the IMU scale (module docstring)."""

    def __init__(self, opts, buf: ImuBuffer, p_CinB: np.ndarray, gravity_known: bool = True):
        self.opts = opts
        self.gravity_known = gravity_known
        self.buf = buf
        self.p_CinB = np.asarray(p_CinB, float)
        self.nodes: list[AlignNode] = []
        self.rest_at_first = False
        self.pending = False
        self.result: AlignmentResult | GravityAlignment | None = None
        self.gyro_fit_deg: tuple[float, float] | None = None  # rotation rms before, after
        self.tries = 0
        self.gave_up = False
        self._next_try = np.inf
        self.gyro_bias = np.zeros(3)
        self.refinements: list[tuple[float, float, float, bool]] = []  # t, factor, std, ok

    def start(self, t0: float, R0: np.ndarray, p0: np.ndarray, t1: float, R1: np.ndarray,
              p1: np.ndarray) -> None:
        """The first map's two keyframes (body rotations R_BtoS, camera positions)."""
        self.nodes = [AlignNode(t0, R0, np.array(p0, float)), AlignNode(t1, R1, np.array(p1))]
        self.rest_at_first = rest_before(self.buf, t0)
        self.pending = True
        self._next_try = t1 + self.opts.imu_window_s

    def add(self, t: float, R_BtoS: np.ndarray, p_CinS: np.ndarray) -> None:
        if (self.pending or self.refining) and t - self.nodes[-1].t >= self.opts.imu_node_dt_s:
            self.nodes.append(AlignNode(t, R_BtoS.copy(), np.array(p_CinS, float)))
        if self.refining:
            keep = t - self.opts.imu_window_s
            while len(self.nodes) > 4 and self.nodes[0].t < keep:
                self.nodes.pop(0)

    @property
    def refining(self) -> bool:
        return self.result is not None and self.result.ok and self.opts.imu_refine_s > 0

    def refine_due(self, t: float) -> bool:
        return (self.refining and t >= self._next_try
                and t - self.nodes[0].t >= 0.9 * self.opts.imu_window_s
                and self.buf.covers(self.nodes[0].t, t))

    def try_refine(self, t: float) -> float | None:
        """The factor that makes the last ``imu_window_s`` metric again, when observable."""
        o = self.opts
        self._next_try = t + o.imu_refine_s
        res = align_visual_inertial(
            self.nodes, self.buf, self.p_CinB, gyro_bias=self.gyro_bias,
            acc_sigma=o.imu_acc_sigma, visual_sigma=o.imu_visual_sigma,
            bias_sigma=o.imu_bias_sigma, max_rel_std=o.imu_refine_max_rel_std)
        self.refinements.append((float(t), float(res.scale), float(res.scale_std), res.ok))
        return float(res.scale) if res.ok else None

    def scale_nodes_about(self, k: float, c: np.ndarray) -> None:
        self.nodes = [AlignNode(n.t, n.R_BtoS, c + k * (n.p_CinS - c)) for n in self.nodes]

    def due(self, t: float) -> bool:
        return self.pending and t >= self._next_try and self.buf.covers(self.nodes[0].t, t)

    def try_align(self, t: float) -> Realignment:
        """One try (module docstring); ``scale`` is None until the scale is observable."""
        o = self.opts
        self.tries += 1
        self._next_try = t + o.imu_retry_s
        R_fix = np.eye(3)
        if self.gravity_known:
            res = align_visual_inertial(
                self.nodes, self.buf, self.p_CinB, gyro_bias=self.gyro_bias,
                rest_at_first=self.rest_at_first, acc_sigma=o.imu_acc_sigma,
                visual_sigma=o.imu_visual_sigma, bias_sigma=o.imu_bias_sigma,
                max_rel_std=o.imu_max_rel_std)
        else:
            fit = gyro_bias_from_rotations(self.nodes, self.buf, self.gyro_bias)
            self.gyro_bias, self.gyro_fit_deg = fit.bias, (fit.rms0_deg, fit.rms_deg)
            w = AlignWeights(o.imu_acc_sigma, o.imu_visual_sigma, o.imu_bias_sigma)
            res = align_with_gravity(self.nodes, self.buf, self.p_CinB, self.gyro_bias,
                                     rest_at_first=self.rest_at_first, weights=w,
                                     max_rel_std=o.imu_max_rel_std)
            if res.ok:
                R_fix = gravity_rotation(res.gravity_S)
        self.result = res
        if res.ok:
            self.pending = False
            self._next_try = t + o.imu_refine_s
            return Realignment(res.scale, R_fix, self.gyro_bias.copy())
        if t - self.nodes[1].t >= o.imu_max_wait_s:
            self.pending, self.gave_up = False, True
        return Realignment(None, R_fix, self.gyro_bias.copy())

    def transform_nodes(self, k: float, R_fix: np.ndarray) -> None:
        """The nodes in the realigned S: turned by ``R_fix`` and scaled by ``k``."""
        self.nodes = [AlignNode(n.t, R_fix @ n.R_BtoS, k * (R_fix @ n.p_CinS))
                      for n in self.nodes]

    def summary(self) -> dict:
        r = self.result
        out: dict = {"tries": self.tries, "nodes": len(self.nodes), "pending": self.pending,
                     "gave_up": self.gave_up, "rest_at_first": self.rest_at_first}
        if r is not None:
            out.update(ok=r.ok, factor=r.scale, factor_std=r.scale_std,
                       acc_bias=r.acc_bias.tolist(), reason=r.reason)
            if isinstance(r, GravityAlignment):
                out["gravity_S"] = r.gravity_S.tolist()
        if self.refinements:
            ok = [r for r in self.refinements if r[3]]
            out["refinements"] = {"tries": len(self.refinements), "applied": len(ok),
                                  "factors": [round(r[1], 5) for r in ok]}
        if not self.gravity_known:
            out["gyro_bias_rad_s"] = self.gyro_bias.tolist()
            if self.gyro_fit_deg is not None:
                out["gyro_fit_rms_deg"] = {"before": self.gyro_fit_deg[0],
                                           "after": self.gyro_fit_deg[1]}
        return out
