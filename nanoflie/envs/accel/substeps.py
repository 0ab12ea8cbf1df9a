"""The free-flight substeps of a whole control period as one ``jax.jit`` call.

:class:`JaxSubsteps` does for a :class:`~nanoflie.envs.vector_batch.VehicleBatch` what
:func:`~nanoflie.envs.vector_step.substeps` does with ``free`` set: per row, substeps
``s_from[i] .. s_to[i] - 1``, each one the uplink's arrivals, the commander, the 500 Hz tick,
the 100 Hz airframe tick and, while the contact gate has the contacts off, the free-flight
physics step; a row whose gate has the contacts on stops with its step pending (``stop[i]``),
for MuJoCo to take on the host.

The rows run under ``jax.vmap`` and the substeps under ``jax.lax.scan`` over the longest
period the batch can ask for, each row masked once it is done, so one compiled program serves
every call of the same batch. The batch's arrays stay the reference: each call copies the
state in, and the results back into those arrays, so the host's MuJoCo steps, resets and
observations see what they always see. The IMU and disturbance draws a period can use are
gathered from their windows first (a few per row), not the whole windows.
"""

from __future__ import annotations

import numpy as np

from nanoflie.envs.accel import require_jax, x64
from nanoflie.sim import airframe_kernels as vk
from nanoflie.sim.onboard_tick import TICK_ATTITUDE, TICK_FUSION

# The per-row state a call carries, in order: the batch attribute (or None where it is built
# here) and whether the call writes it back.
_ROW_STATE = (
    "k", "fresh", "queue", "q_head", "q_len", "cmd", "V", "fus", "pid", "out", "imu_p",
    "bat", "h", "qpos", "qvel", "act", "ctrl", "dflags", "sens_l", "xmat_l", "ncon_l",
)  # fmt: skip


class JaxSubsteps:
    """The JAX twin of the batch's free-flight ``substeps`` call (see the module docstring)."""

    def __init__(self, batch):
        self.jax = require_jax()
        self.b = batch
        self._fn = None
        self._shape = None

    # -- building the program ---------------------------------------------------------------
    def _compile(self, steps: int, imu_n: int, dist_n: int):
        jax = self.jax
        import jax.numpy as jnp

        from nanoflie.envs.accel import airframe as af
        from nanoflie.envs.accel import firmware as fw
        from nanoflie.envs.accel import physics as ph

        b = self.b
        it = tuple(int(x) for x in b.iopt)
        rate_div, fus_div = it[vk.I_RATE_DIV], it[vk.I_FUS_DIV]
        att_div, aero_div = it[vk.I_ATT_DIV], it[vk.I_AERO_DIV]
        motors, record = it[vk.I_MOTORS] != 0, it[vk.I_RECORD] != 0
        ga, aa, c0, a0 = it[vk.I_GYRO], it[vk.I_ACC], it[vk.I_CTRL0], it[vk.I_ACT0]
        qcap = b.queue.shape[1]

        def receive(st, t):
            def arrived(c):
                s = c[0]
                e = s["queue"][s["q_head"]]
                return (s["q_len"] > 0) & (e[0] <= t)

            def take(c):
                s, e = dict(c[0]), c[0]["queue"][c[0]["q_head"]]
                s["cmd"] = af.receive_kernel(s["cmd"], t, e[1], e[2], e[3], jnp.trunc(e[4]))
                s["q_head"] = (s["q_head"] + 1) % qcap
                s["q_len"] = s["q_len"] - 1
                return (s,)

            return jax.lax.while_loop(arrived, take, (st,))[0]

        def tick(st, kk, t, const, sd):
            opt = const["opt"]
            flags = st["h"][vk.H_FLAGS].astype(jnp.int64)
            flags = flags | jnp.where(kk % fus_div == 0, TICK_FUSION, 0)
            att = (kk % att_div == 0) & (not motors)
            flags = flags | jnp.where(att, TICK_ATTITUDE, 0)
            cmd, v = jax.lax.cond(
                att,
                lambda c, v: af.command_kernel(c, t, v, opt),
                lambda c, v: (c, v),
                st["cmd"],
                st["V"],
            )
            noise = st["noise"][st["n_used"]]
            imu, v, fus, pid, out, ctrl = fw.onboard_tick(
                sd, ga, aa, noise, st["imu_p"], v, st["fus"], opt[vk.OPT_TWO_KP],
                opt[vk.OPT_TWO_KI], opt[vk.OPT_FUS_DT], st["pid"], st["gains"], st["out"],
                opt[vk.OPT_ATT_DT], opt[vk.OPT_RATE_DT], st["ctrl"], c0, flags,
            )  # fmt: skip
            return dict(
                st, cmd=cmd, V=v, imu_p=imu, fus=fus, pid=pid, out=out, ctrl=ctrl,
                n_used=st["n_used"] + 1,
            )  # fmt: skip

        def aero(st, t, const, xm, nc):
            d = st["dist"][st["d_used"]]
            v, h, bat, xfrc, dflags = af.aero_kernel(
                t, st["V"], st["h"], st["bat"], st["qpos"], st["qvel"], st["act"], st["ctrl"],
                xm, st["xfrc"], nc, d, st["dflags"], const["opt"], it, const["tables"],
                const["planes"], const["boxes"],
            )  # fmt: skip
            return dict(st, V=v, h=h, bat=bat, xfrc=xfrc, dflags=dflags, d_used=st["d_used"] + 1)

        def one(st, s, const):
            kk = st["k"]
            t = kk * const["opt"][vk.OPT_DT]
            st = receive(st, t)
            fresh = st["fresh"]
            sd = jnp.where(fresh, st["sens_l"], st["sens_b"])
            xm = jnp.where(fresh, st["xmat_l"], st["xmat_b"])
            nc = jnp.where(fresh, st["ncon_l"], st["ncon_b"])
            st = jax.lax.cond(
                kk % rate_div == 0, lambda q: tick(q, kk, t, const, sd), lambda q: q, st
            )
            st = jax.lax.cond(
                kk % aero_div == 0, lambda q: aero(q, t, const, xm, nc), lambda q: q, st
            )
            if record:
                st = dict(st, rec=st["rec"].at[s].set(st["qpos"][:7]))
            st = dict(st, k=kk + 1)
            return jax.lax.cond(
                st["h"][vk.H_GATE_OFF] != 0.0,
                lambda q: _fly(q, const),
                lambda q: dict(q, fresh=False, stop=s, running=False),
                st,
            )

        def _fly(st, const):
            qpos, qvel, act, sens, xmat = ph.freeflight_step(
                st["qpos"], st["qvel"], st["act"], a0, st["ctrl"], c0, st["xfrc"], st["ffp"],
                st["sens_l"], ga, aa, st["xmat_l"],
            )  # fmt: skip
            return dict(
                st, qpos=qpos, qvel=qvel, act=act, sens_l=sens, xmat_l=xmat,
                ncon_l=jnp.zeros_like(st["ncon_l"]), fresh=True,
            )  # fmt: skip

        def row(st, const):
            s0, s1 = st["s_from"], st["s_to"]
            st = dict(st, stop=jnp.where(s0 < s1, s1, st["stop"]), running=s0 < s1)

            def body(q, j):
                s = s0 + j
                live = q["running"] & (s < s1)
                nxt = one(q, s, const)
                return jax.tree_util.tree_map(lambda a, b_: jnp.where(live, a, b_), nxt, q), None

            return jax.lax.scan(body, st, jnp.arange(steps))[0]

        del imu_n, dist_n  # the shapes come with the arrays; they key the cache
        return jax.jit(jax.vmap(row, in_axes=(0, None)))

    # -- one call ---------------------------------------------------------------------------
    def __call__(self) -> None:
        """The batch's ``substeps`` call with ``free`` set, on JAX; results in the batch."""
        b = self.b
        steps = int(b.max_steps)
        aero_div = int(b.iopt[vk.I_AERO_DIV])
        imu_n = steps // int(b.iopt[vk.I_RATE_DIV]) + 1
        dist_n = steps // aero_div + 1
        shape = (steps, imu_n, dist_n)
        with x64():
            if self._fn is None or self._shape != shape:
                self._fn, self._shape = self._compile(*shape), shape
            st = self._rows(imu_n, dist_n)
            const = self._const()
            res = self._fn(st, const)
            self._write(res)

    def _rows(self, imu_n: int, dist_n: int) -> dict:
        b = self.b
        jnp = self.jax.numpy
        st = {name: getattr(b, name) for name in _ROW_STATE}
        body, fb = int(b.iopt[vk.I_BODY]), int(b.iopt[vk.I_FORCE_BODY])
        st.update(
            s_from=b.s_from, s_to=b.s_to, stop=b.stop, gains=b.gains, ffp=b.ffp,
            xfrc=b.xfrc[:, fb], sens_b=b.sens_b, xmat_b=b.xmat_b[:, body], ncon_b=b.ncon_b,
            noise=_window(b.imu_w.buf, b.imu_w.pos, imu_n),
            dist=_window(b.dist_w.buf, b.dist_w.pos, dist_n),
            n_used=np.zeros(b.n, dtype=np.int64), d_used=np.zeros(b.n, dtype=np.int64),
            rec=b.rec if int(b.iopt[vk.I_RECORD]) else np.zeros((b.n, 1, 7)),
        )  # fmt: skip
        return {k: jnp.asarray(v) for k, v in st.items()}

    def _const(self) -> dict:
        jnp = self.jax.numpy
        b = self.b
        return {
            "opt": jnp.asarray(b.opt),
            "tables": tuple(jnp.asarray(a) for a in b.tables),
            "planes": tuple(jnp.asarray(a) for a in b.planes),
            "boxes": tuple(jnp.asarray(a) for a in b.boxes),
        }

    def _write(self, res: dict) -> None:
        b = self.b
        for name in _ROW_STATE:
            getattr(b, name)[...] = np.asarray(res[name])
        b.stop[:] = np.asarray(res["stop"])
        b.xfrc[:, int(b.iopt[vk.I_FORCE_BODY])] = np.asarray(res["xfrc"])
        b.imu_w.pos += np.asarray(res["n_used"])
        b.dist_w.pos += np.asarray(res["d_used"])
        if int(b.iopt[vk.I_RECORD]) != 0:
            b.rec[...] = np.asarray(res["rec"])


def _window(buf: np.ndarray, pos: np.ndarray, n: int) -> np.ndarray:
    """Rows ``buf[i, pos[i] : pos[i] + n]`` (clipped at the end: the host ensured enough)."""
    idx = np.minimum(pos[:, None] + np.arange(n), buf.shape[1] - 1)
    return np.take_along_axis(buf, idx[:, :, None], axis=1)
