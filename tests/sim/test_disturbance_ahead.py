"""Disturbance run ahead in compiled blocks: the same values as one Python step at a time.

``_Reference`` is the per-step Python model as it was before the compiled kernel: one row of
seven normals per step (drawn in blocks of 4096), then the gust's uniforms straight from the
generator. :meth:`Disturbance.take` and :meth:`Disturbance.step`, grouped in any way, must give
the same floats bit for bit and leave the same state.
"""

from __future__ import annotations

import copy
import math
import pickle
from dataclasses import replace

import numpy as np
import pytest

from nanoflie.sim import aero
from nanoflie.sim.aero import Disturbance
from nanoflie.sim.options import DisturbanceOptions

pytestmark = pytest.mark.unit

DT = 0.01
OPTIONS = {
    "default": DisturbanceOptions(),
    "gusty": replace(DisturbanceOptions(), gust_rate_hz=8.0, gust_duration_s=0.05),
    "long gusts": replace(DisturbanceOptions(), gust_rate_hz=3.0, gust_duration_s=0.7),
    "no gusts": replace(DisturbanceOptions(), gust_rate_hz=0.0),
    "disabled": replace(DisturbanceOptions(), enabled=False, gust_rate_hz=8.0),
}


class _Reference:
    """The per-step Python disturbance, kept here as the definition of the sequence."""

    def __init__(self, opts: DisturbanceOptions, rng: np.random.Generator, dt: float):
        self.opts, self.rng, self.dt = opts, rng, dt
        self.wind = [0.0, 0.0, 0.0]
        self.torque = [0.0, 0.0, 0.0]
        self._gust = [0.0, 0.0, 0.0]
        self._gust_left = 0.0
        a = math.exp(-dt / opts.turbulence_tau_s)
        self._a, self._b = a, math.sqrt(1.0 - a * a)
        at = math.exp(-dt / opts.torque_tau_s)
        self._at, self._bt = at, math.sqrt(1.0 - at * at)
        self._buf = np.empty((0, 7))
        self._i = 0

    def _draw(self) -> list[float]:
        if self._i >= len(self._buf):
            self._buf = self.rng.standard_normal((4096, 7))
            self._i = 0
        row = self._buf[self._i].tolist()
        self._i += 1
        return row

    def step(self) -> None:
        o = self.opts
        if not o.enabled:
            return
        n = self._draw()
        s = o.turbulence_std_m_s
        sz = s * o.turbulence_z_ratio
        a, b = self._a, self._b
        self.wind[0] = a * self.wind[0] + b * s * n[0]
        self.wind[1] = a * self.wind[1] + b * s * n[1]
        self.wind[2] = a * self.wind[2] + b * sz * n[2]
        at, bt, ts = self._at, self._bt, o.torque_std_nm
        self.torque[0] = at * self.torque[0] + bt * ts * n[3]
        self.torque[1] = at * self.torque[1] + bt * ts * n[4]
        self.torque[2] = at * self.torque[2] + bt * ts * 0.3 * n[5]
        if self._gust_left > 0.0:
            self._gust_left -= self.dt
            if self._gust_left <= 0.0:
                self._gust = [0.0, 0.0, 0.0]
        elif o.gust_rate_hz > 0.0 and self.rng.random() < o.gust_rate_hz * self.dt:
            heading = self.rng.uniform(0.0, 2.0 * math.pi)
            speed = o.gust_speed_m_s * (0.5 + self.rng.random())
            self._gust = [speed * math.cos(heading), speed * math.sin(heading), 0.0]
            self._gust_left = o.gust_duration_s

    def wind_velocity(self) -> tuple[float, float, float]:
        g, w = self._gust, self.wind
        return (w[0] + g[0], w[1] + g[1], w[2] + g[2])

    def row(self) -> list[float]:
        return [*self.wind_velocity(), *self.torque]


def _pair(opts: DisturbanceOptions, seed: int) -> tuple[_Reference, Disturbance]:
    return (
        _Reference(opts, np.random.default_rng(seed), DT),
        Disturbance(opts, np.random.default_rng(seed), DT),
    )


def _same_state(ref: _Reference, d: Disturbance) -> None:
    assert d.wind == ref.wind
    assert d.torque == ref.torque
    assert d._gust == ref._gust
    assert d._gust_left == ref._gust_left
    assert d.wind_velocity() == ref.wind_velocity()
    assert all(type(x) is float for x in (*d.wind_velocity(), *d.torque, *d.wind))


def _reference_rows(ref: _Reference, n: int) -> np.ndarray:
    rows = []
    for _ in range(n):
        ref.step()
        rows.append(ref.row())
    return np.array(rows).reshape(n, 6)


def _run(ref: _Reference, d: Disturbance, steps: int, rng: np.random.Generator) -> np.ndarray:
    """``steps`` steps of both, ``d`` in a random mix of take(n) and step(); the rows seen."""
    seen, done = [], 0
    while done < steps:
        kind = rng.random()
        if kind < 0.3:
            d.step()
            want = _reference_rows(ref, 1)
            got = np.array([[*d.wind_velocity(), *d.torque]])
        else:
            n = int(rng.integers(0, 6)) if kind < 0.9 else int(rng.integers(6, 400))
            got = np.full((n, 6), np.nan)
            d.take(got)
            want = _reference_rows(ref, n)
        assert np.array_equal(got, want), done
        _same_state(ref, d)
        seen.append(got)
        done += len(got)
    return np.concatenate(seen)


@pytest.mark.parametrize("name", list(OPTIONS))
@pytest.mark.parametrize("seed", [0, 3, 11])
def test_take_and_step_follow_the_per_step_reference(name: str, seed: int):
    ref, d = _pair(OPTIONS[name], seed)
    _same_state(ref, d)
    # 9000 steps cross two of the 4096-row normal blocks (and many uniform blocks when gusty).
    rows = _run(ref, d, 9000, np.random.default_rng(100 + seed))
    if name == "disabled":
        assert not rows.any()
        assert d.rng.bit_generator.state == np.random.default_rng(seed).bit_generator.state
    elif name in ("gusty", "long gusts"):
        assert np.abs(rows[:, :2]).max() > 0.3  # gusts did blow
    d._sync()  # the generator where the per-step model has it
    assert d.rng.bit_generator.state == ref.rng.bit_generator.state


@pytest.mark.parametrize("name", ["gusty", "no gusts"])
def test_block_boundary_inside_one_take(name: str):
    ref, d = _pair(OPTIONS[name], 5)
    first = np.empty((4090, 6))
    d.take(first)
    assert np.array_equal(first, _reference_rows(ref, 4090))
    across = np.empty((12, 6))  # rows 4091..4102: the second normal block starts inside
    d.take(across)
    assert np.array_equal(across, _reference_rows(ref, 12))
    _same_state(ref, d)
    for _ in range(4096 - 8):  # one step at a time up to and over the next boundary
        d.step()
        ref.step()
    _same_state(ref, d)
    tail = np.empty((20, 6))
    d.take(tail)
    assert np.array_equal(tail, _reference_rows(ref, 20))


def test_sync_at_any_time_keeps_the_sequence():
    ref, d = _pair(OPTIONS["gusty"], 7)
    rng = np.random.default_rng(1)
    for _ in range(60):
        n = int(rng.integers(1, 200))
        out = np.empty((n, 6))
        d.take(out)
        assert np.array_equal(out, _reference_rows(ref, n))
        d._sync()
        assert d.rng.bit_generator.state == ref.rng.bit_generator.state


def test_copies_continue_the_same_sequence():
    ref, d = _pair(OPTIONS["gusty"], 9)
    d.take(np.empty((700, 6)))
    _reference_rows(ref, 700)
    for twin in (copy.deepcopy(d), pickle.loads(pickle.dumps(d))):
        _same_state(ref, twin)
        out = np.empty((500, 6))
        twin.take(out)
        assert np.array_equal(out, _reference_rows(copy.deepcopy(ref), 500))
    out = np.empty((3, 6))
    d.take(out)  # the original is untouched by its copies
    assert np.array_equal(out, _reference_rows(ref, 3))


def test_the_interpreted_kernel_gives_the_same_bits(monkeypatch):
    kernel = getattr(aero.disturbance_ahead, "py_func", aero.disturbance_ahead)
    monkeypatch.setattr(aero, "disturbance_ahead", kernel)
    ref, d = _pair(OPTIONS["gusty"], 2)
    _run(ref, d, 600, np.random.default_rng(4))


def test_state_can_be_set():
    d = Disturbance(OPTIONS["disabled"], np.random.default_rng(0), DT)
    d.wind = [0.1, -0.2, 0.05]
    d._gust = [0.3, 0.0, 0.0]
    d.torque = (1e-6, 2e-6, 3e-6)
    out = np.empty((2, 6))
    d.take(out)  # disabled: the state stays as set
    assert out.tolist() == [[0.1 + 0.3, -0.2, 0.05, 1e-6, 2e-6, 3e-6]] * 2
    assert d.wind_velocity() == (0.1 + 0.3, -0.2, 0.05)
