"""The JAX firmware tick agrees with the numba ``onboard_tick`` it twins.

Rows come from real vehicles (a Hover env on each firmware profile, randomly perturbed) and
from random synthetic states with edge cases (zero and negative thrust, mixer saturation,
yaw at +-180 deg, no accelerometer, battery under 2 V), over every combination of the tick
and mode flags; all of them in one ``jax.vmap``. A 200-tick sequence feeds each path its
own outputs back and measures how far the two drift apart.
"""

from __future__ import annotations

import itertools

import gymnasium
import numpy as np
import pytest
from deferred_import import Deferred

import nanoflie.envs  # noqa: F401  (registers the envs)
from nanoflie.firmware.mixer import mix_kernel
from nanoflie.firmware.pid import saturate_int16, wrap_deg
from nanoflie.firmware.stabilizer import (
    MODE_ON_ERROR,
    MODE_SHIFT,
    MODE_VBAT_COMP,
    MODE_YAW_RATE,
)
from nanoflie.sim import accel
from nanoflie.sim import onboard_tick as ot

pytestmark = [
    pytest.mark.unit,
    pytest.mark.skipif(not accel.available(), reason="JAX is not installed"),
]
jax = Deferred("jax")
fw = Deferred("nanoflie.sim.accel.firmware")  # imported when a test first uses them

BITS = (
    ot.TICK_FUSION, ot.TICK_ATTITUDE, ot.TICK_RATES, ot.TICK_MOTORS,
    MODE_ON_ERROR, MODE_YAW_RATE, MODE_SHIFT, MODE_VBAT_COMP,
)  # fmt: skip
ALL_FLAGS = np.array([sum(b for b, on in zip(BITS, c, strict=True) if on)
                      for c in itertools.product((0, 1), repeat=len(BITS))])  # fmt: skip
ARGS = ("sd", "noise", "imu", "v", "fusion", "two_kp", "two_ki", "fusion_dt", "pid", "gains",
        "out", "att_dt", "rate_dt", "ctrl", "flags")  # fmt: skip
OUTS = ("imu", "v", "fusion", "pid", "out", "ctrl")
PWM = slice(ot.V_PWM, ot.V_PWM + 4)
TOL = 1e-9  # |jax - numba| / max(1, |numba|) allowed on the continuous outputs


# -- the two paths ------------------------------------------------------------------------
def numba_ticks(rows, ga, aa, c):
    """The numba tick on copies of each row; the outputs stacked."""
    res = {k: np.array(rows[k], dtype=float) for k in OUTS}
    for i in range(len(rows["flags"])):
        r = {k: res[k][i] for k in OUTS}
        ot.onboard_tick(
            np.ascontiguousarray(rows["sd"][i]), ga, aa, np.ascontiguousarray(rows["noise"][i]),
            r["imu"], r["v"], r["fusion"], float(rows["two_kp"][i]), float(rows["two_ki"][i]),
            float(rows["fusion_dt"][i]), r["pid"], np.ascontiguousarray(rows["gains"][i]),
            r["out"], float(rows["att_dt"][i]), float(rows["rate_dt"][i]), r["ctrl"], c,
            int(rows["flags"][i]),
        )  # fmt: skip
    return res


def jax_tick(ga, aa, c):
    """The twin under ``jax.vmap`` (rows) and ``jax.jit``, ``ga``, ``aa``, ``c`` fixed."""

    def one(sd, noise, imu, v, fusion, two_kp, two_ki, fusion_dt, pid, gains, out, att_dt,
            rate_dt, ctrl, flags):  # fmt: skip
        return fw.onboard_tick(sd, ga, aa, noise, imu, v, fusion, two_kp, two_ki, fusion_dt,
                               pid, gains, out, att_dt, rate_dt, ctrl, c, flags)  # fmt: skip

    return jax.jit(jax.vmap(one))


def jax_ticks(rows, ga, aa, c):
    with accel.x64():
        got = jax_tick(ga, aa, c)(*(jax.numpy.asarray(rows[k]) for k in ARGS))
        return {k: np.asarray(x) for k, x in zip(OUTS, got, strict=True)}


def compare(got, ref) -> dict[str, float]:
    """The largest differences; asserts the integer outputs agree and the rest to ``TOL``."""
    ints_g = np.concatenate([got["v"][:, PWM], got["out"][:, 4:7]], axis=1)
    ints_r = np.concatenate([ref["v"][:, PWM], ref["out"][:, 4:7]], axis=1)
    same = np.all(ints_g == ints_r, axis=1)
    # A truncation may fall the other way where a value sits within rounding of an integer.
    assert (~same).sum() <= max(1, len(same) // 1000), np.flatnonzero(~same)
    assert np.abs(ints_g - ints_r).max() <= 1.0
    rep = {"int_mismatch_rows": float((~same).sum())}
    for k in OUTS:
        a, b = got[k][same].reshape(same.sum(), -1), ref[k][same].reshape(same.sum(), -1)
        assert a.shape == b.shape and np.isfinite(a).all() == np.isfinite(b).all()
        d = np.abs(a - b)
        rep[f"{k}_abs"] = float(d.max())
        rep[f"{k}_rel"] = float((d / np.maximum(1.0, np.abs(b))).max())
        assert rep[f"{k}_rel"] <= TOL, (k, rep)
    return rep


# -- the rows -------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def vehicles():
    """(rows, ga, aa, c) of a Hover vehicle a few steps into a flight, per firmware profile."""
    out = []
    for prof in ("cf1_2014", "cf2"):
        env = gymnasium.make("nanoflie/Hover-v0", config={"vehicle": {"firmware": prof}})
        e = env.unwrapped
        e.reset(seed=3)
        for _ in range(5):
            e.step(e.hover_action)
        veh = e.vehicle
        ctl, p = veh.firmware.controller, veh.firmware.profile
        v = veh.airframe.state.copy()
        v[ot.V_BIAS : ot.V_BIAS + 3] = veh.calibrator.bias  # as VehicleBatch.load does
        v[ot.V_VBAT] = veh.battery.vbat
        fo = veh.fusion.options
        row = dict(
            sd=veh.data.sensordata.copy(), noise=veh.imu.next_row().copy(), imu=veh.imu.p.copy(),
            v=v, fusion=veh.fusion.s.copy(), two_kp=fo.two_kp, two_ki=fo.two_ki,
            fusion_dt=1.0 / p.fusion_hz, pid=ctl.pid.copy(), gains=ctl.gains.copy(),
            out=ctl.out.copy(), att_dt=1.0 / p.attitude_hz, rate_dt=1.0 / p.rate_hz,
            ctrl=veh.data.ctrl.copy(), flags=ctl.mode_flags,
        )  # fmt: skip
        af = veh.airframe
        out.append((row, af.gyro_adr, af.acc_adr, af.ctrl_start))
        env.close()
    return out


def perturbed(row, rng, n):
    """``n`` copies of a real row, randomly perturbed, over all flag combinations."""
    rows = {k: np.repeat(np.asarray(row[k], dtype=float)[None], n, axis=0) for k in ARGS}
    for k in ("sd", "imu", "fusion", "pid", "out", "ctrl"):
        rows[k] = rows[k] * (1.0 + 0.2 * rng.standard_normal(rows[k].shape))
    rows["noise"] = rng.standard_normal((n, 9))
    v = rows["v"]
    v[:, ot.V_EULER : ot.V_EULER + 3] += rng.normal(0.0, 10.0, (n, 3))
    v[:, ot.V_CMD : ot.V_CMD + 3] += rng.normal(0.0, 20.0, (n, 3))
    v[:, ot.V_THRUST] = rng.choice([0.0, 20000.0, 45000.0, 64000.0], n) + rng.uniform(0, 1, n)
    v[:, ot.V_MOTOR_CMD : ot.V_MOTOR_CMD + 4] = rng.uniform(-100.0, 66000.0, (n, 4))
    rows["flags"] = ALL_FLAGS[np.arange(n) % len(ALL_FLAGS)]
    return rows


def _unit(rng, shape):
    x = rng.standard_normal(shape)
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def synthetic(rng, n, nsd=6, nu=4):
    """``n`` random states with edge cases, over all flag combinations."""
    sd = rng.normal(0.0, 3.0, (n, nsd))
    sd[:, 3:6] = rng.normal(0.0, 4.0, (n, 3)) + [0.0, 0.0, 9.81]
    imu = np.abs(rng.normal(0.0, 0.05, (n, 11))) * rng.choice([-1.0, 1.0], (n, 11))
    v = rng.normal(0.0, 1.0, (n, ot.V_SIZE))
    v[:, ot.V_EULER : ot.V_EULER + 3] = rng.uniform(-180.0, 180.0, (n, 3))
    v[:, ot.V_CMD : ot.V_CMD + 3] = rng.uniform(-400.0, 400.0, (n, 3))
    v[:, ot.V_THRUST] = rng.choice([0.0, -50.0, 30000.5, 60000.0, 70000.0], n)
    v[:, ot.V_THRUST] += rng.uniform(0.0, 5000.0, n) * (v[:, ot.V_THRUST] > 0)
    v[:, ot.V_VBAT] = rng.uniform(1.5, 4.3, n)
    v[:, ot.V_SCALE] = rng.uniform(0.3, 0.5, n)
    v[:, ot.V_RATIO] = rng.uniform(-0.5, 2.0, n)
    v[:, ot.V_MGAIN : ot.V_MGAIN + 4] = rng.uniform(0.9, 1.1, (n, 4))
    v[:, ot.V_POLY : ot.V_POLY + 4] = [-0.0148, 0.0472, -0.0185, 0.006] * rng.uniform(
        0.8, 1.2, (n, 4)
    )
    v[:, ot.V_MOTOR_CMD : ot.V_MOTOR_CMD + 4] = rng.uniform(-1000.0, 70000.0, (n, 4))
    fusion = np.concatenate([_unit(rng, (n, 4)), rng.normal(0.0, 1e-3, (n, 3))], axis=1)
    pid = rng.normal(0.0, 30.0, (n, 6, 7))
    pid[:, :, 6] = rng.integers(0, 2, (n, 6))
    gains = np.abs(rng.normal(0.0, 1.0, (n, 6, 5))) * [100.0, 100.0, 1.0, 50.0, 200.0]
    gains[:, :, 4] *= rng.integers(0, 2, (n, 6))  # output limit on and off
    out = rng.normal(0.0, 100.0, (n, 7))
    out[:, 3] = rng.uniform(-180.0, 180.0, n)
    out[:, 4:7] = np.trunc(rng.normal(0.0, 20000.0, (n, 3)))
    rows = dict(
        sd=sd, noise=rng.standard_normal((n, 9)), imu=imu, v=v, fusion=fusion,
        two_kp=rng.uniform(0.0, 2.0, n), two_ki=rng.choice([0.0, 0.002, -0.001], n),
        fusion_dt=rng.choice([0.002, 0.004], n), pid=pid, gains=gains, out=out,
        att_dt=rng.choice([0.002, 0.004], n), rate_dt=rng.choice([0.002, 0.004], n),
        ctrl=rng.normal(0.0, 1.0, (n, nu)), flags=ALL_FLAGS[np.arange(n) % len(ALL_FLAGS)],
    )  # fmt: skip
    _edges(rows, rng)
    return rows


def _edges(rows, rng) -> None:
    """Rows at the corners: no accelerometer, yaw at the wrap, exact 180, flat battery."""
    n = len(rows["flags"])
    k = np.arange(n)
    z = k % 7 == 0  # the accelerometer reads exactly zero
    rows["sd"][z, 3:6] = 0.0
    rows["imu"][z, 3:6] = 0.0
    rows["imu"][z, 9:11] = 0.0
    w = k % 5 == 1  # the yaw setpoint lands exactly on 180 (wraps to +180)
    rows["out"][w, 3], rows["att_dt"][w] = 179.0, 0.004
    rows["v"][w, ot.V_CMD + 2] = 250.0
    rows["v"][w, ot.V_EULER + 2] = rng.choice([-179.999, 179.999, 0.0], w.sum())
    y = k % 5 == 2  # yaw just across the wrap from the setpoint
    rows["out"][y, 3] = -179.9
    rows["v"][y, ot.V_EULER + 2] = 179.9
    b = k % 11 == 3
    rows["v"][b, ot.V_VBAT] = 2.0
    s = k % 3 == 0  # the rate PIDs saturate int16 and the mixer
    rows["gains"][s, 3:6, 0] = 5000.0


# -- the tests ------------------------------------------------------------------------------
def test_real_vehicle_rows_over_all_flags(vehicles):
    rng = np.random.default_rng(11)
    for row, ga, aa, c in vehicles:
        rows = perturbed(row, rng, 2 * len(ALL_FLAGS))
        rep = compare(jax_ticks(rows, ga, aa, c), numba_ticks(rows, ga, aa, c))
        print(row["flags"], rep)


def test_synthetic_rows_over_all_flags():
    rng = np.random.default_rng(12)
    rows = synthetic(rng, 4 * len(ALL_FLAGS))
    ref = numba_ticks(rows, 0, 3, 0)
    rep = compare(jax_ticks(rows, 0, 3, 0), ref)
    print(rep)
    # The cases did happen: saturated mixer, zero thrust, held motors, a reset.
    pwm = ref["v"][:, PWM]
    assert (pwm == 65535).any() and (pwm == 0).any() and ((pwm > 0) & (pwm < 65535)).any()
    off = (rows["v"][:, ot.V_THRUST] <= 0) & (rows["flags"] & ot.TICK_ATTITUDE != 0)
    off &= rows["flags"] & ot.TICK_MOTORS == 0
    assert off.any() and np.all(ref["pid"][off] == 0.0)
    assert (np.abs(ref["out"][:, 4:7]) == 32767).any()


def test_other_sensor_and_ctrl_addresses():
    rng = np.random.default_rng(13)
    rows = synthetic(rng, len(ALL_FLAGS), nsd=9, nu=7)
    rows["sd"][:, 5:8] = rows["sd"][:, 3:6]  # the accelerometer at 5, the gyro at 1
    print(compare(jax_ticks(rows, 1, 5, 2), numba_ticks(rows, 1, 5, 2)))


def test_pieces_at_their_boundaries():
    x = np.array([-540.0, -180.0, 180.0, 540.0, -180.0 - 1e-13, 359.999, -1e-300, 0.0, 1e6 + 0.5])
    y = np.array([32767.5, -32767.5, 1e9, -1e9, -0.9, 0.9, 12.999999, -12.999999, 0.0])
    with accel.x64():
        assert np.array_equal(np.asarray(jax.jit(fw.wrap_deg)(x)), [wrap_deg(a) for a in x])
        got = np.asarray(jax.jit(fw.saturate_int16)(y))
        assert np.array_equal(got, [saturate_int16(a) for a in y])
        rpy = ((0.0, 0.0, 0.0), (30000.0, -9000.0, 5000.0), (-7.0, 3.0, -2.5), (1e5, 1e5, -1e5))
        cases = [
            (t, r, p, yw, sh)
            for t in (0.0, 1000.7, 60000.0, 80000.0)
            for r, p, yw in rpy
            for sh in (False, True)
        ]
        args = [np.array(col) for col in zip(*cases, strict=True)]
        got = np.stack(jax.jit(jax.vmap(fw.mix_kernel))(*args), axis=1)
        assert np.array_equal(got, [mix_kernel(*c) for c in cases])
        th, vb = np.array([0.0, 40000.0, 65000.0, 50000.0]), np.array([2.0, 3.1, 3.0, 1.0])
        got = np.asarray(jax.jit(fw.compensate)(th, vb))
        assert np.array_equal(got, [ot.compensate(a, b) for a, b in zip(th, vb, strict=True)])


def _sequence_inputs(row, rng, n, steps):
    rows = perturbed(row, rng, n)
    modes = int(row["flags"])
    extra = np.array([0, 0, ot.TICK_RATES, ot.TICK_MOTORS] * n)[:n]
    fuse_div = round(row["fusion_dt"] / row["rate_dt"])
    att_div = round(row["att_dt"] / row["rate_dt"])
    t = np.arange(steps)[:, None]
    flags = (modes | extra)[None] | np.where(t % fuse_div == 0, ot.TICK_FUSION, 0)
    flags = flags | np.where((t % att_div == 0) & (extra != ot.TICK_MOTORS), ot.TICK_ATTITUDE, 0)
    sd = rows["sd"][None] + rng.normal(0.0, 0.05, (steps, n, rows["sd"].shape[1]))
    sd[:, :, 3:6] += [0.0, 0.0, 9.81] - rows["sd"][None, :, 3:6]  # about level
    cmd = rng.normal(0.0, 5.0, (steps, n, 4))
    cmd[:, :, 3] = 40000.0 + 2000.0 * np.sin(0.05 * t + np.arange(n))
    cmd[80:90, : n // 2, 3] = 0.0  # a thrust cut: the PIDs reset
    return rows, flags, sd, rng.standard_normal((steps, n, 9)), cmd


def test_200_ticks_fed_back_drift(vehicles):
    steps, n = 200, 16
    rng = np.random.default_rng(14)
    cm = slice(ot.V_CMD, ot.V_THRUST + 1)
    for row, ga, aa, c in vehicles:
        rows, flags, sd, noise, cmd = _sequence_inputs(row, rng, n, steps)
        ref = {k: rows[k].copy() for k in OUTS}
        drift = np.zeros(steps)
        tick = jax_tick(ga, aa, c)

        def body(state, x, tick=tick, rows=rows):
            sd_t, noise_t, cmd_t, flags_t = x
            imu, v, fusion, pid, out, ctrl = state
            v = v.at[:, cm].set(cmd_t)
            new = tick(sd_t, noise_t, imu, v, fusion, rows["two_kp"], rows["two_ki"],
                       rows["fusion_dt"], pid, rows["gains"], out, rows["att_dt"],
                       rows["rate_dt"], ctrl, flags_t)  # fmt: skip
            return new, new

        with accel.x64():
            init = tuple(jax.numpy.asarray(rows[k]) for k in OUTS)
            _, hist = jax.jit(lambda s, xs, body=body: jax.lax.scan(body, s, xs))(
                init, (sd, noise, cmd, flags)
            )
            hist = {k: np.asarray(h) for k, h in zip(OUTS, hist, strict=True)}
        for s in range(steps):
            ref["v"][:, cm] = cmd[s]
            step_rows = dict(rows, sd=sd[s], noise=noise[s], flags=flags[s], **ref)
            ref = numba_ticks(step_rows, ga, aa, c)
            rep = compare({k: hist[k][s] for k in OUTS}, ref)
            drift[s] = max(rep[f"{k}_rel"] for k in OUTS)
        assert np.abs(ref["pid"]).max() > 0.0 and np.ptp(hist["fusion"][:, :, 0]) > 0.0
        print(row["flags"], "drift at 1, 50, 200 ticks:", drift[0], drift[49], drift[-1],
              "max:", drift.max(), "final:", rep)  # fmt: skip
