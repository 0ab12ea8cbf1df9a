"""The JAX twins of the airframe kernels and the free-flight step agree with numba's.

Rows come from a free-flight vector env after a short hover, perturbed with a seeded
generator; each twin runs under ``jax.vmap`` (and ``jax.lax.scan`` for sequences) and is
compared with the numba kernel row by row. The largest differences are printed (``-s``).
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from deferred_import import Deferred

from nanoflie.sim import accel
from nanoflie.sim import airframe_kernels as vk
from nanoflie.sim import freeflight as ffm
from nanoflie.sim.onboard_tick import V_PWM, V_SCALE

pytestmark = [
    pytest.mark.unit,
    pytest.mark.skipif(not accel.available(), reason="JAX is not installed"),
]
jax = Deferred("jax")
ja = Deferred("nanoflie.sim.accel.airframe")
jp = Deferred("nanoflie.sim.accel.physics")  # imported when a test first uses them

N = 256
BIT = 16  # mjDSBL_CONTACT


@pytest.fixture(scope="module")
def rows():
    """The constants and one row of state of a free-flight Hover vector env after 0.2 s."""
    import gymnasium

    import nanoflie.envs  # noqa: F401  (registers the envs)

    vec = gymnasium.make_vec(
        "nanoflie/Hover-v0", num_envs=2, vectorization_mode="vector_entry_point",
        physics="freeflight", config={"episode_s": 2.0},
    )  # fmt: skip
    vec.reset(seed=5)
    for _ in range(10):
        vec.step(vec.unwrapped.hover_action.astype(np.float32))
    b = vec.unwrapped._batch
    fb = int(b.iopt[vk.I_FORCE_BODY])
    r = SimpleNamespace(
        opt=b.opt.copy(), iopt=b.iopt.copy(), tables=tuple(x.copy() for x in b.tables),
        planes=tuple(x.copy() for x in b.planes), boxes=tuple(x.copy() for x in b.boxes),
        ffp=b.ffp.copy(), qpos=b.qpos.copy(), qvel=b.qvel.copy(), act=b.act.copy(),
        ctrl=b.ctrl.copy(), xfrc=b.xfrc[:, fb].copy(), V=b.V.copy(), h=b.h.copy(),
        bat=b.bat.copy(), cmd=b.cmd.copy(), sens=b.sens_l.copy(), xmat=b.xmat_l.copy(),
        dt=b.dt, k=b.k.copy(),
    )  # fmt: skip
    vec.close()
    assert (r.h[:, vk.H_GATE_OFF] != 0).all()  # hovering in free flight
    return r


def _gap(name: str, a, b, rtol: float = 1e-12, floor: float = 1e-2) -> tuple[float, float]:
    """Largest absolute and relative difference of ``a`` (JAX) from ``b`` (numba), checked.

    Each element may differ by ``rtol`` times its size or, for results that cancel, times
    ``floor`` times the largest size in its column (the size of the terms it is made of).
    """
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert a.shape == b.shape, name
    np.testing.assert_array_equal(np.isnan(a), np.isnan(b), err_msg=name)
    fin = np.isfinite(b)
    np.testing.assert_array_equal(a[~fin], b[~fin], err_msg=name)
    a, b = np.where(fin, a, 0.0), np.where(fin, b, 0.0)
    d = np.abs(a - b)
    size = np.maximum(np.abs(a), np.abs(b))
    col = size.reshape(len(size), -1).max(axis=0).reshape(size.shape[1:])
    worst = d / (rtol * np.maximum(size, floor * col) + 1e-300)
    at = np.unravel_index(np.argmax(worst), d.shape)
    assert worst[at] <= 1.0, (name, at, a[at], b[at])
    rel = np.where(size > 0, d / np.where(size > 0, size, 1.0), 0.0)
    print(f"{name}: largest |jax - numba| {d.max():.3g}, relative {rel.max():.3g}")
    return float(d.max()), float(rel.max())


def _quats(rng, n):
    q = rng.standard_normal((n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _rot(q):
    """Row-major rotation matrices of unit quaternions (w, x, y, z)."""
    w, x, y, z = q.T
    return np.stack(
        [
            w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z,
        ],
        axis=1,
    )  # fmt: skip


# -- the commander ----------------------------------------------------------------------------
def test_receive_matches_numba(rows):
    rng = np.random.default_rng(1)
    c = np.tile(rows.cmd[0], (N, 1))
    c[:, vk.C_LOCK] = rng.integers(0, 2, N)
    c[:, vk.C_HAS] = rng.integers(0, 2, N)
    t = rng.uniform(0.0, 5.0, N)
    ang = rng.uniform(-200.0, 200.0, (N, 3))
    ang[::7, 0] = np.nan
    ang[3::11, 1] = np.inf
    ang[5::13, 2] = -np.inf
    ang[::5] = np.where(rng.random((len(ang[::5]), 3)) < 0.5, 180.0, -180.0)
    thrust = rng.integers(-70000, 140000, N)
    thrust[::6] = rng.choice([0, 65536, -65536, 131072, 65535, 1], len(thrust[::6]))
    ref = c.copy()
    for i in range(N):
        vk.receive_kernel(ref[i], t[i], ang[i, 0], ang[i, 1], ang[i, 2], int(thrust[i]))
    with accel.x64():
        f = jax.jit(jax.vmap(ja.receive_kernel))
        got = np.asarray(f(c, t, ang[:, 0], ang[:, 1], ang[:, 2], thrust))
        flt = np.asarray(f(c, t, ang[:, 0], ang[:, 1], ang[:, 2], thrust + 0.75 * np.sign(thrust)))
    np.testing.assert_array_equal(got, ref)
    np.testing.assert_array_equal(flt, ref)  # a float thrust is truncated toward zero
    took = np.isfinite(ang).all(axis=1)
    assert 0 < took.sum() < N
    np.testing.assert_array_equal(ref[~took], c[~took])  # a non-finite packet is dropped
    assert (ref[took, vk.C_HAS] == 1.0).all() and (c[took, vk.C_HAS] == 0.0).any()
    assert ((c[:, vk.C_LOCK] == 1) & (ref[:, vk.C_LOCK] == 0)).any()  # a zero thrust unlocks
    assert ((c[:, vk.C_LOCK] == 1) & (ref[:, vk.C_LOCK] == 1) & took).any()


def test_command_matches_numba(rows):
    rng = np.random.default_rng(2)
    opt = rows.opt
    c = np.zeros((N, 8))
    c[:, vk.C_HAS] = rng.random(N) < 0.85
    c[:, vk.C_T] = rng.uniform(0.0, 3.0, N)
    c[:, vk.C_ROLL : vk.C_YAW + 1] = rng.uniform(-180.0, 180.0, (N, 3))
    c[:, vk.C_THRUST] = rng.choice([0, 999, 1000, 1001, 35000, 60000, 60001, 65535], N)
    c[:, vk.C_LOCK] = rng.random(N) < 0.3
    c[:, vk.C_WD] = rng.integers(0, 4, N)
    age = rng.uniform(-0.1, 1.2 * opt[vk.OPT_SHUT_S], N)
    age[::9] = opt[vk.OPT_STAB_S]
    age[4::9] = opt[vk.OPT_SHUT_S]
    t = c[:, vk.C_T] + age
    v = rows.V[np.arange(N) % len(rows.V)].copy()
    ref_c, ref_v = c.copy(), v.copy()
    for i in range(N):
        vk.command_kernel(ref_c[i], t[i], ref_v[i], opt)
    with accel.x64():
        f = jax.jit(jax.vmap(ja.command_kernel, in_axes=(0, 0, 0, None)))
        got_c, got_v = (np.asarray(x) for x in f(c, t, v, opt))
    np.testing.assert_array_equal(got_c, ref_c)
    np.testing.assert_array_equal(got_v, ref_v)
    np.testing.assert_array_equal(np.signbit(got_v), np.signbit(ref_v))  # -0.0 yaw kept
    for state in range(4):  # inactive, active, levelled, shutdown
        assert (ref_c[:, vk.C_WD] == state).any(), state
    assert ((ref_c[:, vk.C_WD] == 1) & (ref_v[:, 15] == 0) & (c[:, vk.C_LOCK] == 1)).any()
    assert (ref_v[:, 15] == 60000.0).any()


# -- the airframe tick ------------------------------------------------------------------------
def _aero_case(rows, rng, n, nact):
    """n random airframe rows: near and far from the walls and floor, options on and off."""
    t = rng.integers(0, 2000, n) * rows.dt
    opt = np.tile(rows.opt, (n, 1))
    for k in (vk.OPT_DRAG_ON, vk.OPT_GE_ON, vk.OPT_B_DISCHARGE, vk.OPT_B_CAM_ON):
        opt[:, k] = rng.random(n) < 0.6
    opt[:, vk.OPT_GATE_ON] = rng.random(n) < 0.9
    opt[:, vk.OPT_DRAG_XY] *= rng.uniform(0.5, 2.0, n)
    opt[:, vk.OPT_DRAG_Z] = rng.uniform(0.0, 2e-6, n)
    opt[:, vk.OPT_BODY_C] = rng.choice([0.0, 0.01, 0.03], n)
    pos = np.column_stack(
        [rng.uniform(-4.3, 4.3, n), rng.uniform(-3.3, 3.3, n), rng.uniform(-0.05, 3.7, n)]
    )
    pos[::4] = rng.uniform([-1, -1, 0.8], [1, 1, 1.5], (len(pos[::4]), 3))  # far
    pos[1::4, 2] = rng.uniform(-0.02, 0.12, len(pos[1::4]))  # near the floor
    q = _quats(rng, n)
    qpos = np.column_stack([pos, q])
    qvel = rng.standard_normal((n, 6)) * rng.choice([0.0, 0.3, 3.0], (n, 1))
    hover = rows.act[0, 0]
    act = hover * rng.uniform(-0.2, 2.0, (n, nact))
    ctrl = hover * rng.uniform(-0.2, 2.0, (n, nact))
    v = rows.V[np.arange(n) % len(rows.V)].copy()
    v[:, V_PWM : V_PWM + 4] = rng.uniform(-300.0, 65535.0, (n, 4))
    v[::5, V_PWM : V_PWM + 4] = rng.choice([0.0, 0.5, 1.0, -0.5], (len(v[::5]), 4))
    h = np.tile(rows.h[0], (n, 1))
    h[:, vk.H_MASS] *= rng.uniform(0.8, 1.2, n)
    h[:, vk.H_SCALE] *= rng.uniform(0.9, 1.1, n)
    h[:, vk.H_MAXCS] = rng.uniform(0.0, 2.0, n)
    h[:, vk.H_GATE_OFF] = rng.random(n) < 0.5
    h[:, vk.H_GATE_T] = t + rng.choice([-0.05, -1.0, 0.0, 0.02], n)
    bat = np.column_stack(
        [rng.uniform(-0.05, 1.05, n), rng.uniform(2.0, 4.3, n), rng.uniform(0.0, 3.0, n)]
    )
    bat[::10, vk.B_SOC] = rng.uniform(0.0, 1e-4, len(bat[::10]))  # empties in one tick
    bat[::8, vk.B_SOC] = rows.tables[0][rng.integers(0, 12, len(bat[::8]))]  # on table points
    dist = rng.standard_normal((n, 6)) * [0.5, 0.5, 0.2, 1e-5, 1e-5, 1e-5]
    return SimpleNamespace(
        t=t, v=v, h=h, bat=bat, qpos=qpos, qvel=qvel, act=act, ctrl=ctrl, xm=_rot(q),
        xfrc=rng.standard_normal((n, 6)), nc=rng.integers(0, 3, n), dist=dist,
        dflags=rng.integers(0, 64, n), opt=opt,
    )  # fmt: skip


_ROW = ("t", "v", "h", "bat", "qpos", "qvel", "act", "ctrl", "xm", "xfrc", "nc", "dist", "dflags")


def _aero_numba(s, iopt, tables, planes, boxes):
    """numba's aero_kernel on copies of each row; returns (v, h, bat, xfrc, dflags)."""
    v, h, bat, xfrc = s.v.copy(), s.h.copy(), s.bat.copy(), s.xfrc.copy()
    df = s.dflags.astype(np.int32).reshape(-1, 1)
    for i in range(len(s.t)):
        vk.aero_kernel(
            s.t[i], v[i], h[i], bat[i], s.qpos[i], s.qvel[i], s.act[i], s.ctrl[i], s.xm[i],
            xfrc[i], int(s.nc[i]), s.dist[i], df[i], s.opt[i], iopt, tables, planes, boxes,
        )  # fmt: skip
    return v, h, bat, xfrc, df[:, 0]


def _aero_jax(iopt):
    """The twin under vmap; ``opt`` varies per row here to cover the options in one call."""
    io = tuple(int(x) for x in iopt)

    def one(t, v, h, bat, qpos, qvel, act, ctrl, xm, xfrc, nc, dist, dflags, opt, tab, pl, bx):
        return ja.aero_kernel(
            t, v, h, bat, qpos, qvel, act, ctrl, xm, xfrc, nc, dist, dflags, opt, io, tab, pl, bx
        )

    return jax.jit(jax.vmap(one, in_axes=(0,) * 14 + (None,) * 3))


def _geometry(rows, kind):
    empty = (np.zeros((0, 3)), np.zeros((0, 3)))
    return {
        "room": (rows.planes, rows.boxes),
        "floor only": (rows.planes, empty),
        "none": (empty, empty),
    }[kind]


@pytest.mark.parametrize(
    "kind,has_act", [("room", 1), ("floor only", 0), ("none", 0)], ids=["room", "floor", "none"]
)
def test_aero_matches_numba(rows, kind, has_act):
    rng = np.random.default_rng(3)
    planes, boxes = _geometry(rows, kind)
    iopt = rows.iopt.copy()
    iopt[vk.I_HAS_ACT] = has_act
    nact = 4 if has_act else 6
    iopt[vk.I_CTRL0] = 0 if has_act else 2
    s = _aero_case(rows, rng, N, nact)
    ref = _aero_numba(s, iopt, rows.tables, planes, boxes)
    with accel.x64():
        out = _aero_jax(iopt)(*(getattr(s, k) for k in _ROW), s.opt, rows.tables, planes, boxes)
        got = [np.asarray(x) for x in out]
    for name, a, b in zip(("v", "h", "bat", "xfrc"), got, ref[:4], strict=False):
        _gap(f"aero[{kind}] {name}", a, b)
    np.testing.assert_array_equal(got[4], ref[4])
    # what the cases reached: the gate switching both ways, ground effect, battery empty
    was, now = (s.dflags & BIT) != 0, (ref[4] & BIT) != 0
    far = ref[1][:, vk.H_GATE_OFF] != 0
    if kind != "none":
        assert (~was & now).any() and (was & ~now).any()
        assert (far & ~(s.h[:, vk.H_GATE_OFF] != 0)).any() and (~far).any()
    else:
        ran = (s.opt[:, vk.OPT_GATE_ON] != 0) & ~(s.t < s.h[:, vk.H_GATE_T])
        assert ran.any() and far[ran].all()  # nothing to touch: contacts off
    gain = ref[0][:, V_SCALE] / s.h[:, vk.H_SCALE]
    on = s.opt[:, vk.OPT_GE_ON] != 0
    assert (gain[on] > 1.0 + 1e-6).any() and (gain[~on] == 1.0).all()
    assert (gain[on] == rows.opt[vk.OPT_GE_MAX]).any()
    drag = s.opt[:, vk.OPT_DRAG_ON] != 0  # off: the airframe's body drag alone
    body = -s.opt[:, vk.OPT_BODY_C, None] * (s.qvel[:, :3] - s.dist[:, :3])
    np.testing.assert_array_equal(ref[3][~drag, :3], body[~drag])
    assert (np.abs(ref[3][drag, :3] - body[drag]) > 1e-6).any()
    drained = s.opt[:, vk.OPT_B_DISCHARGE] != 0
    assert (ref[2][drained, vk.B_SOC] < s.bat[drained, vk.B_SOC]).any()
    assert (ref[2][drained, vk.B_SOC] == 0.0).any()
    assert (ref[2][~drained, vk.B_SOC] == s.bat[~drained, vk.B_SOC]).all()


def test_aero_ticks_in_a_scan(rows):
    # 300 airframe ticks fed back (battery draining, the gate rechecking) on both paths.
    rng = np.random.default_rng(4)
    n, ticks = 32, 300
    s = _aero_case(rows, rng, n, 4)
    s.opt[:, vk.OPT_B_DISCHARGE] = 1.0
    s.opt[:, vk.OPT_B_CAP] = rng.uniform(0.5, 5.0, n)  # tiny batteries: some empty in the run
    s.bat[:, vk.B_SOC] = rng.uniform(0.2, 1.0, n)
    s.h[:, vk.H_GATE_T] = -1.0
    adt = rows.opt[vk.OPT_AERO_DT]
    ref = [s.v.copy(), s.h.copy(), s.bat.copy(), s.xfrc.copy(), s.dflags.copy()]
    for k in range(ticks):
        r = SimpleNamespace(**{**vars(s), "t": s.t + k * adt})
        r.v, r.h, r.bat, r.xfrc, r.dflags = ref
        ref = list(_aero_numba(r, rows.iopt, rows.tables, rows.planes, rows.boxes))
    f = _aero_jax(rows.iopt)

    def tick(carry, k):
        v, h, bat, xfrc, df = carry
        out = f(
            s.t + k * adt, v, h, bat, s.qpos, s.qvel, s.act, s.ctrl, s.xm, xfrc, s.nc,
            s.dist, df, s.opt, rows.tables, rows.planes, rows.boxes,
        )  # fmt: skip
        return out, None

    with accel.x64():
        init = (s.v, s.h, s.bat, s.xfrc, jax.numpy.asarray(s.dflags))
        got, _ = jax.jit(lambda c: jax.lax.scan(tick, c, jax.numpy.arange(ticks)))(init)
        got = [np.asarray(x) for x in got]
    for name, a, b in zip(("v", "h", "bat", "xfrc"), got, ref[:4], strict=False):
        _gap(f"aero scan {name}", a, b)
    np.testing.assert_array_equal(got[4], ref[4])
    assert (ref[2][:, vk.B_SOC] == 0.0).any() and (ref[2][:, vk.B_SOC] > 0.0).any()


# -- the free-flight step ---------------------------------------------------------------------
def _ff_case(rows, rng, n):
    """n random free-flight rows around the env's own: tumbling, resting, clamped controls."""
    i = np.arange(n) % len(rows.qpos)
    p = rows.ffp[i].copy()
    p[:, ffm.P_MASS] *= rng.uniform(0.8, 1.2, n)
    p[:, ffm.P_I : ffm.P_I + 3] *= rng.uniform(0.8, 1.2, (n, 3))
    p[:, ffm.P_TAU : ffm.P_TAU + 4] *= rng.uniform(0.5, 1.5, (n, 4))
    qpos = rows.qpos[i].copy()
    qpos[:, :3] += rng.standard_normal((n, 3))
    qpos[:, 3:] = _quats(rng, n) * rng.uniform(0.5, 2.0, (n, 1))
    qvel = rng.standard_normal((n, 6)) * [1, 1, 1, 5, 5, 5]
    qvel[::8, 3:] = 0.0
    qvel[1::8, 3:] = 1e-17
    act = rng.uniform(-0.05, 0.35, (n, 4))
    ctrl = rng.uniform(-0.1, 0.4, (n, 4))
    xfrc = rng.standard_normal((n, 6)) * [1e-2, 1e-2, 1e-2, 1e-5, 1e-5, 1e-5]
    sens = rng.standard_normal((n, rows.sens.shape[1]))
    return SimpleNamespace(
        qpos=qpos, qvel=qvel, act=act, ctrl=ctrl, xfrc=xfrc, p=p, sens=sens,
        xmat=rng.standard_normal((n, 9)),
    )  # fmt: skip


def _ff_numba(s, iopt, steps=1):
    """numba's step, ``steps`` times fed back, on copies; returns (qpos, qvel, act, sens, xmat)."""
    out = [s.qpos.copy(), s.qvel.copy(), s.act.copy(), s.sens.copy(), s.xmat.copy()]
    a0, c0 = int(iopt[vk.I_ACT0]), int(iopt[vk.I_CTRL0])
    gyro, acc = int(iopt[vk.I_GYRO]), int(iopt[vk.I_ACC])
    qp, qv, ac, se, xm = out
    for i in range(len(qp)):
        for _ in range(steps):
            ffm.freeflight_step(
                qp[i], qv[i], ac[i], a0, s.ctrl[i], c0, s.xfrc[i], s.p[i], se[i], gyro, acc, xm[i]
            )
    return out


def _ff_jax(iopt, steps=1):
    a0, c0 = int(iopt[vk.I_ACT0]), int(iopt[vk.I_CTRL0])
    gyro, acc = int(iopt[vk.I_GYRO]), int(iopt[vk.I_ACC])

    def one(qpos, qvel, act, ctrl, xfrc, p, sens, xmat):
        def step(carry, _):
            qp, qv, ac, se, xm = carry
            return jp.freeflight_step(qp, qv, ac, a0, ctrl, c0, xfrc, p, se, gyro, acc, xm), None

        return jax.lax.scan(step, (qpos, qvel, act, sens, xmat), None, length=steps)[0]

    return jax.jit(jax.vmap(one))


def _ff_run(s, iopt, steps):
    with accel.x64():
        out = _ff_jax(iopt, steps)(s.qpos, s.qvel, s.act, s.ctrl, s.xfrc, s.p, s.sens, s.xmat)
        return [np.asarray(x) for x in out]


_FF = ("qpos", "qvel", "act", "sens", "xmat")


def test_freeflight_step_matches_numba(rows):
    s = _ff_case(rows, np.random.default_rng(5), N)
    ref = _ff_numba(s, rows.iopt)
    got = _ff_run(s, rows.iopt, 1)
    for name, a, b in zip(_FF, got, ref, strict=True):
        _gap(f"freeflight step {name}", a, b)
    lo, hi = rows.ffp[0, ffm.P_CLO], rows.ffp[0, ffm.P_CHI]
    assert (s.ctrl < lo).any() and (s.ctrl > hi).any()  # the clamp was exercised


def test_freeflight_sequence_drift(rows):
    # 200 steps fed back on both paths, from tumbling rows: the drift stays at rounding.
    s = _ff_case(rows, np.random.default_rng(6), 64)
    ref = _ff_numba(s, rows.iopt, 200)
    got = _ff_run(s, rows.iopt, 200)
    for name, a, b in zip(_FF, got, ref, strict=True):
        _gap(f"freeflight 200 steps {name}", a, b, rtol=1e-10)


def test_freeflight_hover_of_the_env(rows):
    # 500 steps (1 s) of the env's own rows, real parameters, at their hover controls.
    rng = np.random.default_rng(7)
    n = 16
    i = np.arange(n) % len(rows.qpos)
    s = SimpleNamespace(
        qpos=rows.qpos[i].copy(), qvel=rows.qvel[i].copy(), act=rows.act[i].copy(),
        ctrl=rows.ctrl[i].copy(), xfrc=rows.xfrc[i].copy(), p=rows.ffp[i].copy(),
        sens=rows.sens[i].copy(), xmat=rows.xmat[i].copy(),
    )  # fmt: skip
    s.qvel[2:] += 1e-3 * rng.standard_normal((n - 2, 6))  # rows 0, 1: the env's state as is
    s.ctrl[2:] *= 1.0 + 1e-3 * rng.standard_normal((n - 2, 4))
    ref = _ff_numba(s, rows.iopt, 500)
    got = _ff_run(s, rows.iopt, 500)
    for name, a, b in zip(_FF, got, ref, strict=True):
        _gap(f"freeflight hover 500 steps {name}", a, b, rtol=1e-10)
    assert np.abs(ref[0][:, :3] - s.qpos[:, :3]).max() > 1e-3  # the vehicles did move
