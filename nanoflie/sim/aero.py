"""Aerodynamic effects: rotor drag, ground effect and a seeded disturbance model.

- Rotor drag (Förster 2015): F_B = K * sum(omega) * v_B with K_xy = -9.1785e-7 and
  K_z = -10.311e-7 kg/rad, applied against the air-relative velocity in the body frame.
- Ground effect (Cheeseman and Bennett 1955): T_IGE / T_OGE = 1 / (1 - (R / 4z)^2),
  capped so it stays finite on the floor.
- Disturbances: an Ornstein-Uhlenbeck wind (turbulence, e.g. from the room's air handling and
  the vehicle's own recirculating downwash) plus Poisson gusts, and a small random torque;
  stepped compiled, any number of 100 Hz ticks per call (:meth:`Disturbance.take`), with the
  same values however the ticks are grouped.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from nanoflie.core.jit import array_property, njit
from nanoflie.sim.options import AeroOptions, DisturbanceOptions


def ground_effect_gain(height_m: float, opts: AeroOptions) -> float:
    if not opts.ground_effect or height_m <= 0.0:
        return opts.ground_effect_max_gain if opts.ground_effect else 1.0
    ratio = opts.rotor_radius_m / (4.0 * height_m)
    denom = 1.0 - ratio * ratio
    if denom <= 1.0 / opts.ground_effect_max_gain:
        return opts.ground_effect_max_gain
    return 1.0 / denom


# The disturbance's state array: wind (3), torque (3), gust (3), gust time left, then the
# constants of its step, the enabled flag and the positions in its blocks of draws.
S_WIND, S_TORQUE, S_GUST, S_GUST_LEFT = 0, 3, 6, 9
S_A, S_B, S_AT, S_BT, S_DT = 10, 11, 12, 13, 14
S_STD, S_Z_RATIO, S_TORQUE_STD, S_RATE, S_GUST_SPEED, S_GUST_DUR = 15, 16, 17, 18, 19, 20
S_ON, S_ZI, S_UI = 21, 22, 23
S_SIZE = 24
NORMAL_ROWS = 4096  # the normal draws come in blocks of NORMAL_ROWS x 7
UNIFORM_BLOCK = 1024  # the gust uniforms, drawn ahead of need


def _vector_property(i: int, doc: str) -> property:
    """Three floats of the disturbance's state array from ``i`` on, read as a list."""

    def get(obj) -> list[float]:
        m = obj._m
        return [m[i], m[i + 1], m[i + 2]]

    def set(obj, value) -> None:
        obj._s[i : i + 3] = value

    return property(get, set, doc=doc)


class Disturbance:
    """Wind velocity (world frame) and a body torque, updated at a fixed step ``dt``.

    Each step moves an Ornstein-Uhlenbeck wind (x, y and a weaker z) and torque by one row of
    seven normal draws (drawn in blocks of 4096 rows; the seventh is unused), then either
    counts down the running gust or, with probability ``gust_rate_hz * dt``, starts one (a
    uniform for the chance, then one for the heading and one for the speed). The options are
    read when the object is made. Disabled, a step changes nothing and draws nothing.

    The steps run compiled (:func:`disturbance_ahead`), as many at a time as :meth:`take` asks
    for. The gust uniforms are drawn ahead in blocks; before the next block of normals the
    generator is put back to where one-step-at-a-time drawing would have it (the state before
    the uniform block, then as many uniforms as were used), so the sequence is the same
    however the steps are grouped.
    """

    def __init__(self, opts: DisturbanceOptions, rng: np.random.Generator, dt: float):
        self._opts = opts
        self.rng = rng
        self._dt = dt
        a = math.exp(-dt / opts.turbulence_tau_s)
        at = math.exp(-dt / opts.torque_tau_s)
        s = np.zeros(S_SIZE)
        s[S_A:] = (
            a, math.sqrt(1.0 - a * a), at, math.sqrt(1.0 - at * at), dt,
            opts.turbulence_std_m_s, opts.turbulence_z_ratio, opts.torque_std_nm,
            opts.gust_rate_hz, opts.gust_speed_m_s, opts.gust_duration_s, float(opts.enabled),
            NORMAL_ROWS, UNIFORM_BLOCK,
        )  # fmt: skip
        self._s = s
        self._m = s.data  # a memoryview: quick reads of single floats
        self._z = np.empty((NORMAL_ROWS, 7))
        self._u = np.empty(UNIFORM_BLOCK)
        self._u_state: Mapping[str, Any] | None = None  # the state before the uniform block
        self._row = np.empty((1, 6))

    opts = property(lambda self: self._opts, doc="The options (read when the object was made).")
    dt = property(lambda self: self._dt, doc="The step, s.")

    def take(self, out: np.ndarray) -> None:
        """Run ``len(out)`` steps; row ``j`` of ``out`` (n x 6, float64): after step ``j + 1``.

        A row holds the wind velocity (:meth:`wind_velocity`, m/s) and the torque (N m).
        """
        s, z, u = self._s, self._z, self._u
        j = disturbance_ahead(s, z, u, out, 0)
        while j < len(out):  # a block of draws ran out
            self._refill()
            j = disturbance_ahead(s, z, u, out, j)

    def step(self) -> None:
        """One step."""
        if disturbance_ahead(self._s, self._z, self._u, self._row, 0) == 0:
            self._refill()
            disturbance_ahead(self._s, self._z, self._u, self._row, 0)

    def _refill(self) -> None:
        s = self._s
        if s[S_ZI] >= NORMAL_ROWS:
            self._sync()
            self.rng.standard_normal(out=self._z)
            s[S_ZI] = 0.0
        if s[S_RATE] > 0.0 and s[S_UI] > UNIFORM_BLOCK - 3:
            self._sync()
            self._u_state = self.rng.bit_generator.state
            self.rng.random(out=self._u)
            s[S_UI] = 0.0

    def _sync(self) -> None:
        """The generator where one-step-at-a-time drawing has it: after the uniforms used."""
        if self._u_state is None:
            return
        self.rng.bit_generator.state = self._u_state
        used = int(self._s[S_UI])
        if used:
            self.rng.random(used)
        self._u_state = None
        self._s[S_UI] = UNIFORM_BLOCK

    wind = _vector_property(S_WIND, "The turbulent wind (without the gust), m/s, world frame.")
    torque = _vector_property(S_TORQUE, "The random torque, N m, body frame.")
    _gust = _vector_property(S_GUST, "The running gust's wind, m/s (zero between gusts).")
    _gust_left = array_property("_s", S_GUST_LEFT, "The running gust's time left, s.")

    def wind_velocity(self) -> tuple[float, float, float]:
        """Turbulence plus gust, m/s, world frame."""
        m = self._m
        return (m[0] + m[6], m[1] + m[7], m[2] + m[8])

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        del state["_m"]  # a memoryview neither pickles nor copies
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._m = self._s.data


@njit
def disturbance_ahead(s, z, u, out, j):
    """:meth:`Disturbance.step` for rows ``j`` on of ``out``, operation for operation.

    ``s``: the state array (see ``S_*``); ``z``: the block of normals and ``u`` the gust
    uniforms, read from ``s[S_ZI]`` and ``s[S_UI]`` on. Stops at the end of ``out``, of ``z``
    or (three short of) the end of ``u`` while gusts can start; returns the next row of ``out``.
    """
    nout = out.shape[0]
    if s[S_ON] == 0.0:  # disabled: the state stays
        while j < nout:
            for k in range(3):
                out[j, k] = s[k] + s[S_GUST + k]
                out[j, 3 + k] = s[S_TORQUE + k]
            j += 1
        return j
    a, b, at, bt, dt = s[S_A], s[S_B], s[S_AT], s[S_BT], s[S_DT]
    sd, ts = s[S_STD], s[S_TORQUE_STD]
    sz = sd * s[S_Z_RATIO]
    rate, gspeed, gdur = s[S_RATE], s[S_GUST_SPEED], s[S_GUST_DUR]
    zi, ui = int(s[S_ZI]), int(s[S_UI])
    nz, nu = z.shape[0], u.shape[0]
    while j < nout and zi < nz and (rate <= 0.0 or ui <= nu - 3):
        n = z[zi]
        zi += 1
        s[0] = a * s[0] + b * sd * n[0]
        s[1] = a * s[1] + b * sd * n[1]
        s[2] = a * s[2] + b * sz * n[2]
        s[3] = at * s[3] + bt * ts * n[3]
        s[4] = at * s[4] + bt * ts * n[4]
        s[5] = at * s[5] + bt * ts * 0.3 * n[5]
        if s[S_GUST_LEFT] > 0.0:
            s[S_GUST_LEFT] -= dt
            if s[S_GUST_LEFT] <= 0.0:
                s[6] = s[7] = s[8] = 0.0
        elif rate > 0.0:
            ui += 1
            if u[ui - 1] < rate * dt:  # as rng.uniform(0, 2 pi) and 0.5 + rng.random()
                heading = (2.0 * math.pi - 0.0) * u[ui] + 0.0
                speed = gspeed * (0.5 + u[ui + 1])
                ui += 2
                s[6] = speed * math.cos(heading)
                s[7] = speed * math.sin(heading)
                s[8] = 0.0
                s[S_GUST_LEFT] = gdur
        for k in range(3):
            out[j, k] = s[k] + s[S_GUST + k]
            out[j, 3 + k] = s[S_TORQUE + k]
        j += 1
    s[S_ZI] = zi
    s[S_UI] = ui
    return j
