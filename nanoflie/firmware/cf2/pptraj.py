"""Piecewise polynomial trajectories (``pptraj.c``), float32 as the firmware computes them.

A :class:`Poly4d` is one piece: four degree-7 polynomials (x, y, z in m, yaw in rad) with
the coefficients in ascending order, and its duration in s. A :class:`PiecewiseTraj` is a
sequence of pieces evaluated from ``t_begin`` on, stretched by ``timescale``, rotated about
z by ``shift_yaw`` and then translated by ``shift``. Past its end the trajectory holds the
last piece's end point with zero derivatives. The reversed evaluation walks the pieces
backwards; as in the C it applies ``shift`` but not ``shift_yaw``.

``poly4d_eval`` also gives the body rates of the differentially flat quadrotor
(Mellinger & Kumar 2011): the jerk orthogonal to the thrust direction over the thrust
magnitude, projected on the body axes, and the yaw rate scaled by the body z's vertical part.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

import numpy as np

from nanoflie.firmware.cf2.filters import M_PI_F, ONE, ZERO, F, cosf, sinf, sqrtf
from nanoflie.firmware.cf2.types import TrajPoint, Vec3

PP_DEGREE = 7
PP_SIZE = PP_DEGREE + 1
GRAV = F(9.81)
POLY4D_FORMAT = "<33f"  # struct poly4d: float p[4][8]; float duration
POLY4D_SIZE = struct.calcsize(POLY4D_FORMAT)  # 132 bytes

_DER = np.arange(1, PP_SIZE, dtype=np.float32)  # i * p[i]
_TWO_PI = F(2.0) * M_PI_F


def normalize_radians(angle: np.float32) -> np.float32:
    """math3d.h ``normalize_radians``: wrap into [-pi, pi] with a truncated ``fmodf``."""
    a = F(angle)
    signed_pi = M_PI_F if not np.signbit(a) else -M_PI_F
    return F(np.fmod(a + signed_pi, _TWO_PI)) - signed_pi


def shortest_signed_angle_radians(start: np.float32, goal: np.float32) -> np.float32:
    """math3d.h: ``(goal - start)`` wrapped into [-pi, pi) with a floored modulo."""
    x = (F(goal) - F(start)) + M_PI_F
    return (x - F(np.floor(x / _TWO_PI)) * _TWO_PI) - M_PI_F


@dataclass
class Poly4d:
    """``struct poly4d``: ``p`` is a (4, 8) float32 array (x, y, z, yaw)."""

    p: np.ndarray = field(default_factory=lambda: np.zeros((4, PP_SIZE), np.float32))
    duration: np.float32 = ZERO

    def copy(self) -> Poly4d:
        return Poly4d(self.p.copy(), self.duration)

    def stretchtime(self, s: np.float32) -> None:
        """``poly4d_stretchtime``: e.g. s = 2 makes the piece take twice as long."""
        recip = ONE / F(s)
        scales = np.empty(PP_DEGREE, np.float32)
        scale = recip
        for i in range(PP_DEGREE):
            scales[i] = scale
            scale = scale * recip
        self.p[:, 1:] *= scales
        self.duration = self.duration * F(s)

    def shift(self, x: np.float32, y: np.float32, z: np.float32, yaw: np.float32) -> None:
        self.p[:, 0] += np.array([x, y, z, yaw], np.float32)

    def reflect(self) -> None:
        """``polyreflect`` on all four: p_after(-t) == p_before(t)."""
        self.p[:, 1::2] = -self.p[:, 1::2]


def polyval4(p: np.ndarray, t: np.float32) -> np.ndarray:
    """Horner's rule on the four polynomials at once (per element as the C loop)."""
    x = np.zeros(4, np.float32)
    for i in range(PP_DEGREE, -1, -1):
        x = x * t + p[:, i]
    return x


def polyder4(p: np.ndarray) -> np.ndarray:
    d = np.zeros_like(p)
    d[:, :PP_DEGREE] = p[:, 1:] * _DER
    return d


def _dot(a, b) -> np.float32:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _scl(s, v):
    return (s * v[0], s * v[1], s * v[2])


def _normalize(v):
    return _scl(ONE / sqrtf(_dot(v, v)), v)  # vdiv multiplies by the reciprocal


def _vec(v) -> Vec3:
    return Vec3(float(v[0]), float(v[1]), float(v[2]))


def poly4d_eval(piece: Poly4d, t: np.float32) -> TrajPoint:
    """``poly4d_eval``: position, derivatives, yaw and the flat body rates at ``t``."""
    t = F(t)
    v0 = polyval4(piece.p, t)
    d1 = polyder4(piece.p)
    v1 = polyval4(d1, t)
    d2 = polyder4(d1)
    acc = polyval4(d2, t)
    jerk = polyval4(polyder4(d2), t)
    yaw, dyaw = v0[3], v1[3]
    thrust = (acc[0] + ZERO, acc[1] + ZERO, acc[2] + GRAV)
    z_body = _normalize(thrust)
    x_world = (cosf(yaw), sinf(yaw), ZERO)
    y_body = _normalize(_cross(z_body, x_world))
    x_body = _cross(y_body, z_body)
    proj = _scl(_dot(jerk, z_body), z_body)
    jerk_orth = (jerk[0] - proj[0], jerk[1] - proj[1], jerk[2] - proj[2])
    h_w = _scl(ONE / sqrtf(_dot(thrust, thrust)), jerk_orth)
    omega = Vec3(float(-_dot(h_w, y_body)), float(_dot(h_w, x_body)), float(z_body[2] * dyaw))
    return TrajPoint(
        pos=_vec(v0), vel=_vec(v1), acc=_vec(acc), omega=omega, yaw=float(yaw), jerk=_vec(jerk)
    )


def traj_eval_invalid() -> TrajPoint:
    """The C's invalid goal: a NaN position (the other fields are undefined there)."""
    nan = float("nan")
    return TrajPoint(pos=Vec3(nan, nan, nan))


def is_traj_eval_valid(ev: TrajPoint) -> bool:
    p = ev.pos
    return not (p.x != p.x or p.y != p.y or p.z != p.z)


def traj_eval_transform(ev: TrajPoint, shift: Vec3, rotation: np.float32) -> None:
    """Rotate pos, vel and acc about z by ``rotation`` (Rodrigues, as ``mrotz``), add it to
    the yaw and ``shift`` to the position (omega and jerk stay as they are)."""
    rot = normalize_radians(rotation)
    s, c = sinf(rot), cosf(rot)
    diag = ONE - (ONE - c)  # I + sin K + (1 - cos) K^2, summed as madd3 does
    for name in ("pos", "vel", "acc"):
        v = getattr(ev, name)
        x, y, z = F(v.x), F(v.y), F(v.z)
        rx = diag * x + (-s) * y + ZERO * z
        ry = s * x + diag * y + ZERO * z
        rz = ZERO * x + ZERO * y + ONE * z
        setattr(ev, name, Vec3(float(rx), float(ry), float(rz)))
    ev.yaw = float(F(ev.yaw) + rot)
    p = ev.pos
    ev.pos = Vec3(
        float(F(p.x) + F(shift.x)), float(F(p.y) + F(shift.y)), float(F(p.z) + F(shift.z))
    )


def _hold(ev: TrajPoint) -> TrajPoint:
    ev.vel, ev.acc, ev.jerk, ev.omega = Vec3(), Vec3(), Vec3(), Vec3()
    return ev


@dataclass
class PiecewiseTraj:
    """``struct piecewise_traj`` (``n_pieces`` is ``len(pieces)``, at most 255)."""

    pieces: list[Poly4d] = field(default_factory=list)
    t_begin: np.float32 = ZERO
    timescale: np.float32 = ONE
    shift: Vec3 = field(default_factory=Vec3)
    shift_yaw: np.float32 = ZERO

    @property
    def n_pieces(self) -> int:
        return len(self.pieces) & 0xFF  # unsigned char

    def duration(self) -> np.float32:
        """``piecewise_duration``: the summed durations times the timescale."""
        total = ZERO
        for piece in self.pieces[: self.n_pieces]:
            total = total + piece.duration
        return total * F(self.timescale)

    def is_finished(self, t: float) -> bool:
        return bool((F(t) - F(self.t_begin)) >= self.duration())

    def eval(self, t: float) -> TrajPoint:
        """``piecewise_eval`` (with no pieces, where the C reads out of bounds: invalid)."""
        if self.n_pieces == 0:
            return traj_eval_invalid()
        ts = F(self.timescale)
        t = F(t) - F(self.t_begin)
        for piece in self.pieces[: self.n_pieces]:
            span = piece.duration * ts
            if t <= span:
                tmp = piece.copy()
                tmp.stretchtime(ts)
                ev = poly4d_eval(tmp, t)
                traj_eval_transform(ev, self.shift, self.shift_yaw)
                return ev
            t = t - span
        end = self.pieces[self.n_pieces - 1]
        ev = poly4d_eval(end, end.duration)
        traj_eval_transform(ev, self.shift, self.shift_yaw)
        return _hold(ev)

    def eval_reversed(self, t: float) -> TrajPoint:
        """``piecewise_eval_reversed`` (invalid with no pieces)."""
        if self.n_pieces == 0:
            return traj_eval_invalid()
        ts = F(self.timescale)
        t = F(t) - F(self.t_begin)
        sx, sy, sz = F(self.shift.x), F(self.shift.y), F(self.shift.z)
        for piece in reversed(self.pieces[: self.n_pieces]):
            span = piece.duration * ts
            if t <= span:
                tmp = piece.copy()
                tmp.shift(sx, sy, sz, ZERO)
                tmp.stretchtime(ts)
                tmp.reflect()
                return poly4d_eval(tmp, t - span)
            t = t - span
        ev = poly4d_eval(self.pieces[0], ZERO)
        p = ev.pos
        ev.pos = Vec3(float(F(p.x) + sx), float(F(p.y) + sy), float(F(p.z) + sz))
        return _hold(ev)


def poly7_nojerk(
    T: np.float32,
    x0: np.float32,
    dx0: np.float32,
    ddx0: np.float32,
    xf: np.float32,
    dxf: np.float32,
    ddxf: np.float32,
) -> np.ndarray:
    """The degree-7 rest-to-rest-jerk polynomial from (x, v, a) at 0 to (x, v, a) at T."""
    T, x0, dx0, ddx0 = F(T), F(x0), F(dx0), F(ddx0)
    xf, dxf, ddxf = F(xf), F(dxf), F(ddxf)
    p = np.zeros(PP_SIZE, np.float32)
    n = F  # integer literals of the C, as floats
    if T <= ZERO:
        p[0], p[1], p[2] = xf, dxf, ddxf / n(2)
        return p
    T2 = T * T
    T3 = T2 * T
    T4 = T3 * T
    T5 = T4 * T
    T6 = T5 * T
    T7 = T6 * T
    p[0], p[1], p[2], p[3] = x0, dx0, ddx0 / n(2), ZERO
    p[4] = -(
        n(5)
        * (n(14) * x0 - n(14) * xf + n(8) * T * dx0 + n(6) * T * dxf + n(2) * T2 * ddx0 - T2 * ddxf)
    ) / (n(2) * T4)
    p[5] = (
        n(84) * x0
        - n(84) * xf
        + n(45) * T * dx0
        + n(39) * T * dxf
        + n(10) * T2 * ddx0
        - n(7) * T2 * ddxf
    ) / T5
    p[6] = -(
        n(140) * x0
        - n(140) * xf
        + n(72) * T * dx0
        + n(68) * T * dxf
        + n(15) * T2 * ddx0
        - n(13) * T2 * ddxf
    ) / (n(2) * T6)
    p[7] = (
        n(2) * (n(10) * x0 - n(10) * xf + n(5) * T * dx0 + n(5) * T * dxf + T2 * ddx0 - T2 * ddxf)
    ) / T7
    return p


def plan_7th_order_no_jerk(
    traj: PiecewiseTraj,
    duration: float,
    p0: Vec3,
    y0: float,
    v0: Vec3,
    dy0: float,
    a0: Vec3,
    p1: Vec3,
    y1: float,
    v1: Vec3,
    dy1: float,
    a1: Vec3,
) -> None:
    """``piecewise_plan_7th_order_no_jerk``: one piece into ``traj`` (``shift_yaw`` is left
    as it was, as in the C)."""
    d = F(duration)
    piece = Poly4d(duration=d)
    for i, axis in enumerate("xyz"):
        piece.p[i] = poly7_nojerk(
            d,
            getattr(p0, axis),
            getattr(v0, axis),
            getattr(a0, axis),
            getattr(p1, axis),
            getattr(v1, axis),
            getattr(a1, axis),
        )
    piece.p[3] = poly7_nojerk(d, y0, dy0, ZERO, y1, dy1, ZERO)
    traj.pieces = [piece]
    traj.timescale = ONE
    traj.shift = Vec3()


def pieces_from_memory(buf: bytes, offset: int, n_pieces: int) -> list[Poly4d]:
    """The pieces of an uncompressed (``poly4d``) trajectory stored at ``offset`` in the
    high-level commander's trajectory memory: 33 little-endian float32 each (x, y, z, yaw
    coefficients in ascending order, then the duration)."""
    end = offset + n_pieces * POLY4D_SIZE
    if offset < 0 or n_pieces < 0 or end > len(buf):
        raise ValueError(
            f"{n_pieces} pieces at offset {offset} need {end} bytes, the memory has {len(buf)}"
        )
    pieces = []
    for k in range(n_pieces):
        vals = struct.unpack_from(POLY4D_FORMAT, buf, offset + k * POLY4D_SIZE)
        coeffs = np.array(vals[:32], np.float32).reshape(4, PP_SIZE)
        pieces.append(Poly4d(coeffs, F(vals[32])))
    return pieces
