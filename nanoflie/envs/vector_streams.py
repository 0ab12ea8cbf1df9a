"""The vector env's random streams: each vehicle's IMU, disturbance and uplink draws, in blocks.

Each vehicle of the single env draws from three dedicated generators while it flies (see
:class:`~nanoflie.core.rng.RandomStreams`): ``imu`` (:class:`~nanoflie.sim.sensors.imu.ImuNoise`,
normal blocks of 4096 x 9), ``disturbance`` (:class:`~nanoflie.sim.aero.Disturbance`: normal
blocks of 4096 x 7, and one uniform per 100 Hz tick between them for the gusts) and ``uplink``
(:class:`~nanoflie.sim.link.DelayLine`: 2048 normals then 2048 uniforms, one pair per packet).
The vector env draws the very same values, but in windows that the compiled step reads
(``tests/envs/test_vector_env.py`` checks them against the objects' own draws):

- IMU: ``standard_normal((a, 9))`` then ``standard_normal((b, 9))`` yields the same rows as
  ``standard_normal((a + b, 9))`` when nothing else draws in between, so the rows come in
  windows of any size.
- Disturbance: the process depends on nothing but its own draws, so the vehicle's own object
  runs ahead a window of ticks at a time (:meth:`Disturbance.take
  <nanoflie.sim.aero.Disturbance.take>`: wind velocity and torque after each tick), the same
  sequence as one tick at a time.
- Uplink: one 2048-pair block per row at a time, as the delay line draws it.
"""

from __future__ import annotations

import numpy as np

from nanoflie.sim.aero import Disturbance


class ImuWindows:
    """(N, rows, 9) windows of each vehicle's IMU normals; ``pos`` the next row to use."""

    def __init__(self, n: int, rows: int):
        self.buf = np.zeros((n, rows, 9))
        self.pos = np.zeros(n, dtype=np.int64)
        self.end = np.zeros(n, dtype=np.int64)
        self.rngs: list = [None] * n

    def load(self, i: int, imu) -> None:
        """Row ``i`` takes over ``imu`` (an :class:`ImuNoise` that no longer draws itself)."""
        self.rngs[i] = (imu.rng, imu.buf[imu.i :].copy())
        self.pos[i] = self.end[i] = 0

    def ensure(self, need: np.ndarray) -> None:
        """Every row ``i`` has at least ``need[i]`` rows left."""
        short = np.flatnonzero(self.end - self.pos < need)
        rows = self.buf.shape[1]
        for i in short.tolist():
            left = int(self.end[i] - self.pos[i])
            self.buf[i, :left] = self.buf[i, self.pos[i] : self.end[i]]
            rng, rest = self.rngs[i]
            m = min(len(rest), rows - left)  # the rows the vehicle drew before it was loaded
            self.buf[i, left : left + m] = rest[:m]
            if m:
                self.rngs[i] = (rng, rest[m:])
            self.buf[i, left + m :] = rng.standard_normal((rows - left - m, 9))
            self.pos[i], self.end[i] = 0, rows


class UplinkDraws:
    """(N, 2048) normals and uniforms of each vehicle's uplink, as its delay line draws them."""

    def __init__(self, n: int):
        self.noise = np.zeros((n, 2048))
        self.u = np.zeros((n, 2048))
        self.pos = np.zeros(n, dtype=np.int64)
        self.end = np.zeros(n, dtype=np.int64)
        self.rngs: list = [None] * n

    def load(self, i: int, line) -> None:
        self.rngs[i] = line.rng
        m = len(line._noise)
        if m not in (0, 2048):
            raise ValueError("the uplink's block is not 2048 draws")
        self.noise[i, :m], self.u[i, :m] = line._noise, line._u
        self.pos[i], self.end[i] = line._i, m

    def ensure(self, rows: np.ndarray) -> None:
        """Each of ``rows`` has a draw left for one packet."""
        for i in rows[self.pos[rows] >= self.end[rows]].tolist():
            rng = self.rngs[i]
            self.noise[i] = rng.standard_normal(2048)
            self.u[i] = rng.random(2048)
            self.pos[i], self.end[i] = 0, 2048


class DisturbanceWindows:
    """(N, ticks, 6) windows of each vehicle's disturbance, wind velocity and torque per tick."""

    def __init__(self, n: int, ticks: int):
        self.buf = np.zeros((n, ticks, 6))
        self.pos = np.zeros(n, dtype=np.int64)
        self.end = np.zeros(n, dtype=np.int64)
        self.src: list = [None] * n  # each row's Disturbance

    def load(self, i: int, dist: Disturbance) -> None:
        """Row ``i`` takes over ``dist`` (which from now on runs ahead of the row's ticks)."""
        self.src[i] = dist
        self.pos[i] = self.end[i] = 0

    def ensure(self, need: np.ndarray) -> None:
        """Every row ``i`` has at least ``need[i]`` ticks left."""
        short = np.flatnonzero(self.end - self.pos < need)
        for i in short.tolist():
            left = int(self.end[i] - self.pos[i])
            self.buf[i, :left] = self.buf[i, self.pos[i] : self.end[i]]
            self.src[i].take(self.buf[i, left:])
            self.pos[i], self.end[i] = 0, self.buf.shape[1]
