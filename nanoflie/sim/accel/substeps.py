"""The free-flight substeps of a whole control period as one ``jax.jit`` call.

:class:`JaxSubsteps` does for a :class:`~nanoflie.envs.vector_batch.VehicleBatch` what
:func:`~nanoflie.envs.vector_step.substeps` does with ``free`` set: per row, substeps
``s_from[i] .. s_to[i] - 1``, each one the uplink's arrivals, the commander, the 500 Hz tick,
the 100 Hz airframe tick and, while the contact gate has the contacts off, the free-flight
physics step; a row whose gate has the contacts on stops with its step pending (``stop[i]``),
for MuJoCo to take on the host.

The rows run under ``jax.vmap`` and the substeps under ``jax.lax.scan`` over the call's
longest row, each row masked once it is done; the compiled program is kept for every later
call (of any batch) with the same layout. The batch's arrays stay the reference: each call
copies the state in, and the results back into those arrays, so the host's MuJoCo steps,
resets and observations see what they always see. The IMU and disturbance draws a period can use are
gathered from their windows first (a few per row), not the whole windows.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np

from nanoflie.sim import airframe_kernels as vk
from nanoflie.sim.accel import require_jax, x64
from nanoflie.sim.onboard_tick import TICK_ATTITUDE, TICK_FUSION

# The batch's per-row arrays a call carries and writes back (by attribute name).
_ROW_STATE = (
    "k", "fresh", "queue", "q_head", "q_len", "cmd", "V", "fus", "pid", "out", "imu_p",
    "bat", "h", "qpos", "qvel", "act", "ctrl", "dflags", "sens_l", "xmat_l", "ncon_l",
)  # fmt: skip


class _Static(NamedTuple):
    """The batch's integer constants the program is traced with (``iopt``: the ``I_*``)."""

    iopt: tuple[int, ...]
    qcap: int
    steps: int


class Packing:
    """Per-row arrays of several shapes and dtypes as the columns of one float64 matrix.

    One matrix crosses between the host and the device each way per call, rather than one
    transfer per array (on a GPU each transfer costs tens of microseconds). Integers and flags
    travel as float64, exact below 2**53.
    """

    def __init__(self, arrays: dict[str, np.ndarray]):
        self.fields = []
        o = 0
        for name, a in arrays.items():
            size = int(np.prod(a.shape[1:], dtype=np.int64))
            self.fields.append((name, a.shape[1:], a.dtype, o, size))
            o += size
        self.width = o
        self._key = tuple((n, sh, dt.str) for n, sh, dt, *_ in self.fields)

    def __eq__(self, other) -> bool:
        return isinstance(other, Packing) and self._key == other._key

    def __hash__(self) -> int:
        return hash(self._key)

    def pack(self, arrays: dict[str, np.ndarray]) -> np.ndarray:
        n = len(next(iter(arrays.values())))
        m = np.empty((n, self.width))
        for name, _, _, o, size in self.fields:
            m[:, o : o + size] = np.asarray(arrays[name]).reshape(n, size)
        return m

    def unpack(self, m: np.ndarray) -> dict[str, np.ndarray]:
        n = m.shape[0]
        return {
            name: m[:, o : o + size].reshape((n,) + shape).astype(dtype, copy=False)
            for name, shape, dtype, o, size in self.fields
        }

    def traced_unpack(self, jnp, row) -> dict:
        """One row's arrays from its packed vector (inside the program)."""
        return {
            name: row[o : o + size].reshape(shape).astype(jnp.dtype(dtype))
            for name, shape, dtype, o, size in self.fields
        }

    def traced_pack(self, jnp, d: dict):
        """One row's packed vector (inside the program)."""
        return jnp.concatenate([jnp.ravel(d[name]).astype(jnp.float64) for name, *_ in self.fields])


class JaxSubsteps:
    """The JAX twin of the batch's free-flight ``substeps`` call (see the module docstring)."""

    def __init__(self, batch):
        self.jax = require_jax()
        self.b = batch
        self._iopt: tuple[int, ...] | None = None  # the batch's constants, once it has them
        self._const = None
        self._packs: dict[tuple, tuple[Packing, Packing]] = {}

    def __call__(self) -> None:
        """The batch's ``substeps`` call with ``free`` set, on JAX; results in the batch."""
        b = self.b
        steps = int(np.max(b.s_to - b.s_from, initial=0))
        if steps <= 0:
            return
        st, ro = self._state(), self._inputs(steps)
        # The layouts follow the call: the draw windows grow with its longest row, the record
        # with the batch's longest period.
        key = (steps, st["rec"].shape if "rec" in st else None)
        packs = self._packs.get(key)
        if packs is None:
            packs = self._packs[key] = Packing(st), Packing(ro)
        pst, pro = packs
        with x64():
            if self._const is None:
                self._const = self._constants()
                self._iopt = tuple(int(x) for x in b.iopt)
            phase = self._phase()
            cfg = _Static(self._iopt, int(b.queue.shape[1]), steps)
            fn = _program(self.jax, cfg, pst, pro, phase is not None)
            out = fn(pst.pack(st), pro.pack(ro), self._const, np.int64(phase or 0))
            self._write(pst.unpack(np.asarray(out)))

    def _phase(self) -> int | None:
        """The rows' common step count modulo every divider, if they share one."""
        b, it = self.b, self.b.iopt
        period = math.lcm(*(int(it[i]) for i in (vk.I_RATE_DIV, vk.I_FUS_DIV, vk.I_ATT_DIV)))
        period = math.lcm(period, int(it[vk.I_AERO_DIV]))
        ph = b.k[b.s_to > b.s_from] % period
        return int(ph[0]) if len(ph) and (ph == ph[0]).all() else None

    def _state(self) -> dict[str, np.ndarray]:
        b = self.b
        st = {name: getattr(b, name) for name in _ROW_STATE}
        zero = np.zeros(b.n, dtype=np.int64)
        st.update(stop=b.stop, xfrc=b.xfrc[:, int(b.iopt[vk.I_FORCE_BODY])], n_used=zero)
        st.update(d_used=zero, running=np.zeros(b.n, dtype=bool))
        if int(b.iopt[vk.I_RECORD]):
            st["rec"] = b.rec
        return st

    def _inputs(self, steps: int) -> dict[str, np.ndarray]:
        b = self.b
        it = b.iopt
        return dict(
            s_from=b.s_from, s_to=b.s_to, gains=b.gains, ffp=b.ffp, sens_b=b.sens_b,
            xmat_b=b.xmat_b[:, int(it[vk.I_BODY])], ncon_b=b.ncon_b,
            noise=_window(b.imu_w.buf, b.imu_w.pos, steps // int(it[vk.I_RATE_DIV]) + 1),
            dist=_window(b.dist_w.buf, b.dist_w.pos, steps // int(it[vk.I_AERO_DIV]) + 1),
        )  # fmt: skip

    def _constants(self) -> dict:
        jnp = self.jax.numpy
        b = self.b
        return {
            "opt": jnp.asarray(b.opt),
            "tables": tuple(jnp.asarray(a) for a in b.tables),
            "planes": tuple(jnp.asarray(a) for a in b.planes),
            "boxes": tuple(jnp.asarray(a) for a in b.boxes),
        }

    def _write(self, res: dict[str, np.ndarray]) -> None:
        b = self.b
        for name in _ROW_STATE:
            getattr(b, name)[...] = res[name]
        b.stop[:] = res["stop"]
        b.xfrc[:, int(b.iopt[vk.I_FORCE_BODY])] = res["xfrc"]
        b.imu_w.pos += res["n_used"]
        b.dist_w.pos += res["d_used"]
        if "rec" in res:
            b.rec[...] = res["rec"]


# -- the traced program ---------------------------------------------------------------------
@functools.lru_cache(maxsize=64)  # batches of the same layout share their compiled programs
def _program(jax, cfg: _Static, pst: Packing, pro: Packing, aligned: bool):
    """``f(state, inputs, constants, phase) -> state``, packed: every row's substeps, compiled.

    ``aligned``: every row's step count is ``phase`` modulo the firmware's and the airframe's
    dividers at the call's start, so whether substep ``j`` ticks is the same for all rows, and
    the ticks are real branches taken once for the batch rather than computed for every row on
    every substep and selected.
    """
    jnp = jax.numpy
    record = "rec" in [f[0] for f in pst.fields]

    def row(x, y, const, phase):
        st, ro = pst.traced_unpack(jnp, x), pro.traced_unpack(jnp, y)
        s0, s1 = ro["s_from"], ro["s_to"]
        st = dict(st, stop=jnp.where(s0 < s1, s1, st["stop"]), running=s0 < s1)

        def body(q, j):
            s = s0 + j
            live = q["running"] & (s < s1)
            nxt = _substep(jax, cfg, q, ro, s, const, phase + j if aligned else None)
            if record:  # one row of the record, not the whole record, selected
                rec = q["rec"].at[s].set(jnp.where(live, q["qpos"][:7], q["rec"][s]))
                nxt, q = dict(nxt, rec=rec), dict(q, rec=rec)
            return jax.tree_util.tree_map(lambda a, b_: jnp.where(live, a, b_), nxt, q), None

        return pst.traced_pack(jnp, jax.lax.scan(body, st, jnp.arange(cfg.steps))[0])

    return jax.jit(jax.vmap(row, in_axes=(0, 0, None, None)))


def _substep(jax, cfg: _Static, st: dict, ro: dict, s, const: dict, kb) -> dict:
    """One substep of one row: :func:`~nanoflie.envs.vector_step.substeps`'s loop body.

    ``kb``: the step count the ticks follow, the same for the whole batch (``None``: each
    row's own, and every tick is computed and selected).
    """
    jnp = jax.numpy
    kk = st["k"]
    t = kk * const["opt"][vk.OPT_DT]
    st = _receive(jax, cfg, st, t)
    fresh = st["fresh"]
    sd = jnp.where(fresh, st["sens_l"], ro["sens_b"])
    xm = jnp.where(fresh, st["xmat_l"], ro["xmat_b"])
    nc = jnp.where(fresh, st["ncon_l"], ro["ncon_b"])
    kt = kk if kb is None else kb
    when = _Ticks(jax, kt, kb is not None)
    st = when(cfg.iopt[vk.I_RATE_DIV], lambda q: _tick(jax, cfg, q, ro, t, const, sd, when), st)
    st = when(cfg.iopt[vk.I_AERO_DIV], lambda q: _aero(cfg, q, ro, t, const, xm, nc), st)
    st = dict(st, k=kk + 1)
    free = st["h"][vk.H_GATE_OFF] != 0.0
    st = _pick(jnp, free, _fly(jnp, cfg, st, ro), st)
    return _pick(jnp, ~free, {"fresh": False, "stop": s, "running": False}, st)


class _Ticks:
    """``when(div, f, st)``: ``st`` updated by ``f`` on the substeps whose count ``div`` divides."""

    def __init__(self, jax, k, shared: bool):
        self.jax, self.k, self.shared = jax, k, shared

    def due(self, div: int):
        return True if div == 1 else self.k % div == 0

    def __call__(self, div: int, f, st: dict) -> dict:
        pred = self.due(div)
        if pred is True:
            return dict(st, **f(st))
        jnp = self.jax.numpy
        if not self.shared:
            return _pick(jnp, pred, f(st), st)

        def taken(q):
            new = f(q)
            return dict(q, **{k: jnp.asarray(v, dtype=q[k].dtype) for k, v in new.items()})

        return self.jax.lax.cond(pred, taken, lambda q: q, st)


def _pick(jnp, pred, new: dict, st: dict) -> dict:
    """``st`` with the entries of ``new`` where ``pred`` holds."""
    return dict(st, **{k: jnp.where(pred, v, st[k]) for k, v in new.items()})


def _receive(jax, cfg: _Static, st: dict, t) -> dict:
    """The uplink packets that have arrived by ``t``, to the commander in order."""
    from nanoflie.sim.accel import airframe as af

    def arrived(q):
        return (q["q_len"] > 0) & (q["queue"][q["q_head"]][0] <= t)

    def take(q):
        e = q["queue"][q["q_head"]]
        cmd = af.receive_kernel(q["cmd"], t, e[1], e[2], e[3], jax.numpy.trunc(e[4]))
        return dict(q, cmd=cmd, q_head=(q["q_head"] + 1) % cfg.qcap, q_len=q["q_len"] - 1)

    return jax.lax.while_loop(arrived, take, st)


def _tick(jax, cfg: _Static, st: dict, ro: dict, t, const: dict, sd, when) -> dict:
    """The 500 Hz firmware tick (and the commander on attitude ticks)."""
    from nanoflie.sim.accel import airframe as af
    from nanoflie.sim.accel import firmware as fw

    jnp = jax.numpy
    opt = const["opt"]
    flags = st["h"][vk.H_FLAGS].astype(jnp.int64)
    flags = flags | jnp.where(when.due(cfg.iopt[vk.I_FUS_DIV]), TICK_FUSION, 0)
    if cfg.iopt[vk.I_MOTORS] == 0:
        flags = flags | jnp.where(when.due(cfg.iopt[vk.I_ATT_DIV]), TICK_ATTITUDE, 0)
        st = when(cfg.iopt[vk.I_ATT_DIV], lambda q: _command(af, q, t, opt), st)
    v = st["V"]
    i = cfg.iopt
    imu, v, fus, pid, out, ctrl = fw.onboard_tick(
        sd, i[vk.I_GYRO], i[vk.I_ACC], ro["noise"][st["n_used"]], st["imu_p"], v, st["fus"],
        opt[vk.OPT_TWO_KP], opt[vk.OPT_TWO_KI], opt[vk.OPT_FUS_DT], st["pid"], ro["gains"],
        st["out"], opt[vk.OPT_ATT_DT], opt[vk.OPT_RATE_DT], st["ctrl"], i[vk.I_CTRL0], flags,
    )  # fmt: skip
    return dict(
        cmd=st["cmd"], V=v, imu_p=imu, fus=fus, pid=pid, out=out, ctrl=ctrl, n_used=st["n_used"] + 1
    )  # fmt: skip


def _command(af, st: dict, t, opt) -> dict:
    """The commander on an attitude tick: the setpoint (or its timeouts) into ``V``."""
    cmd, v = af.command_kernel(st["cmd"], t, st["V"], opt)
    return {"cmd": cmd, "V": v}


def _aero(cfg: _Static, st: dict, ro: dict, t, const: dict, xm, nc) -> dict:
    """The 100 Hz airframe tick: drag, ground effect, battery, contact gate."""
    from nanoflie.sim.accel import airframe as af

    v, h, bat, xfrc, dflags = af.aero_kernel(
        t, st["V"], st["h"], st["bat"], st["qpos"], st["qvel"], st["act"], st["ctrl"], xm,
        st["xfrc"], nc, ro["dist"][st["d_used"]], st["dflags"], const["opt"], cfg.iopt,
        const["tables"], const["planes"], const["boxes"],
    )  # fmt: skip
    return dict(V=v, h=h, bat=bat, xfrc=xfrc, dflags=dflags, d_used=st["d_used"] + 1)


def _fly(jnp, cfg: _Static, st: dict, ro: dict) -> dict:
    """The free-flight physics step (the contact gate has the contacts off)."""
    from nanoflie.sim.accel import physics as ph

    qpos, qvel, act, sens, xmat = ph.freeflight_step(
        st["qpos"], st["qvel"], st["act"], cfg.iopt[vk.I_ACT0], st["ctrl"], cfg.iopt[vk.I_CTRL0],
        st["xfrc"], ro["ffp"], st["sens_l"], cfg.iopt[vk.I_GYRO], cfg.iopt[vk.I_ACC], st["xmat_l"],
    )  # fmt: skip
    return dict(
        qpos=qpos, qvel=qvel, act=act, sens_l=sens, xmat_l=xmat,
        ncon_l=jnp.zeros_like(st["ncon_l"]), fresh=True,
    )  # fmt: skip


def _window(buf: np.ndarray, pos: np.ndarray, n: int) -> np.ndarray:
    """Rows ``buf[i, pos[i] : pos[i] + n]`` (clipped at the end: the host ensured enough)."""
    idx = np.minimum(pos[:, None] + np.arange(n), buf.shape[1] - 1)
    return np.take_along_axis(buf, idx[:, :, None], axis=1)
