"""A compiled free-flight step of the vehicle's rigid body: ``mj_step`` without contacts.

While the contact gate (:class:`~nanoflie.sim.world.ContactGate`) has switched the vehicle's
contacts off, MuJoCo integrates nothing but one free rigid body: gravity, the four rotor
actuators (site transmissions with a first-order lag, ``dyntype`` filterexact) and the
external wrench in ``xfrc_applied``. :func:`freeflight_step` does that step for one vehicle,
in the order ``mj_step`` does it with the semi-implicit Euler integrator:

1. kinematics at the current state: the body rotation ``R`` from the normalised quaternion;
2. the actuator force of each rotor, ``act`` (gain 1, no bias) along its gear, at its site;
   the external force at the centre of mass and the external torque, both in the world frame;
3. accelerations: ``a = (R f_B + f_ext) / m + g`` and ``I dw/dt = tau_B - w x (I w)`` in the
   body frame (the free joint's angular velocity is in the body frame);
4. the sensors at the current state: the gyro reads ``w``, the accelerometer ``R^T (a - g)``;
5. the rotor lag ``act += (ctrl - act) / tau * tau * (1 - exp(-dt / tau))`` (ctrl clamped to
   its range), the velocities ``v += a dt``, ``w += dw/dt dt``, then the position with the new
   velocity and the quaternion rotated by ``w dt`` in the body frame.

It is not bit-identical to MuJoCo (another order of floating-point operations), so MuJoCo
stays the reference path; ``tests/envs/test_vector_env.py`` reports the largest
difference over a hover and a waypoint flight. :func:`freeflight_params` reads the constants
from a model, and refuses models this step does not describe.

Parameters, per vehicle, in ``p``: mass, the diagonal inertia (3), gravity (3), the time step,
per rotor the lag time constant (4), the control range (4 low, 4 high), the gear (4 x 6) and
the site position relative to the centre of mass in the body frame (4 x 3).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from nanoflie.core.jit import njit

P_MASS, P_I, P_G, P_DT, P_TAU, P_CLO, P_CHI, P_GEAR, P_SITE = 0, 1, 4, 7, 8, 12, 16, 20, 44
P_SIZE = 56


def freeflight_params(
    m: mujoco.MjModel,
    root: int,
    actuators: list[int],
    check: bool = True,
    cache: dict | None = None,
) -> np.ndarray:
    """The step's constants for the free body ``root`` of ``m`` driven by ``actuators``.

    ``check=False`` skips the test that the model is one this step describes (for a model
    already checked, whose masses and lags alone have changed since). ``cache``: a dict kept
    with the model (``World.cache``); the check and the rotor sites' offsets, which masses and
    lags do not change, are done once per model and kept there.
    """
    bodies = [b for b in range(m.nbody) if b != 0 and int(m.body_rootid[b]) == root]
    key = ("freeflight", root, tuple(actuators))
    sites = cache.get(key) if cache is not None else None
    why = _unsupported(m, root, bodies, actuators) if check and sites is None else ""
    if why:
        raise ValueError(f"the free-flight step does not describe this model: {why}")
    if sites is None:
        sites = [_site_in_root(m, int(m.actuator_trnid[a, 0]), root) for a in actuators]
        if cache is not None:
            cache[key] = sites
    mass = float(sum(m.body_mass[b] for b in bodies))
    heavy = [b for b in bodies if m.body_mass[b] > 0.0]
    inertia = np.sum([m.body_inertia[b] for b in heavy], axis=0)
    p = np.zeros(P_SIZE)
    p[P_MASS] = mass
    p[P_I : P_I + 3] = inertia
    p[P_G : P_G + 3] = m.opt.gravity
    p[P_DT] = m.opt.timestep
    for j, a in enumerate(actuators):
        p[P_TAU + j] = max(mujoco.mjMINVAL, m.actuator_dynprm[a, 0])
        p[P_CLO + j], p[P_CHI + j] = m.actuator_ctrlrange[a]
        p[P_GEAR + 6 * j : P_GEAR + 6 * j + 6] = m.actuator_gear[a]
        p[P_SITE + 3 * j : P_SITE + 3 * j + 3] = sites[j]
    return p


def _unsupported(m, root: int, bodies: list[int], actuators: list[int]) -> str:
    if m.opt.integrator != mujoco.mjtIntegrator.mjINT_EULER:
        return "the integrator is not Euler"
    if m.opt.density or m.opt.viscosity or m.nu != len(actuators) or len(actuators) != 4:
        return "fluid forces, or actuators other than the four rotors"
    if m.body_jntnum[root] != 1 or m.jnt_type[m.body_jntadr[root]] != mujoco.mjtJoint.mjJNT_FREE:
        return "the vehicle's root is not one free joint"
    if m.nv != 6 or any(m.body_jntnum[b] for b in bodies if b != root):
        return "other degrees of freedom"
    dof = m.jnt_dofadr[m.body_jntadr[root]]
    if np.any(m.dof_damping[dof : dof + 6]) or np.any(m.dof_armature[dof : dof + 6]):
        return "joint damping or armature"
    for b in bodies:
        if m.body_mass[b] > 0.0 and (
            np.any(_body_in_root(m, b, root)[0]) or np.any(m.body_ipos[b])
            or not np.allclose(m.body_iquat[b], (1, 0, 0, 0))
            or not np.allclose(_body_in_root(m, b, root)[1], (1, 0, 0, 0))
        ):  # fmt: skip
            return "a mass whose centre or axes are off the root frame"
    for a in actuators:
        ok = (
            m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_SITE
            and m.actuator_dyntype[a] == mujoco.mjtDyn.mjDYN_FILTEREXACT
            and m.actuator_gaintype[a] == mujoco.mjtGain.mjGAIN_FIXED
            and m.actuator_gainprm[a, 0] == 1.0
            and m.actuator_biastype[a] == mujoco.mjtBias.mjBIAS_NONE
            and m.actuator_ctrllimited[a]
            and not m.actuator_actlimited[a]
        )
        if not ok:
            return f"actuator {a} is not a lagged site thrust with gain 1"
    return ""


def _body_in_root(m, b: int, root: int) -> tuple[np.ndarray, np.ndarray]:
    """Body ``b``'s position and orientation in the root body's frame (fixed offsets)."""
    pos, quat = np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])
    while b != root:
        q2 = np.zeros(4)
        mujoco.mju_mulQuat(q2, m.body_quat[b], quat)
        r = np.zeros(3)
        mujoco.mju_rotVecQuat(r, pos, m.body_quat[b])
        pos, quat = r + m.body_pos[b], q2
        b = int(m.body_parentid[b])
    return pos, quat


def _site_in_root(m, site: int, root: int) -> np.ndarray:
    b = int(m.site_bodyid[site])
    pos, quat = _body_in_root(m, b, root)
    if not np.allclose(quat, (1, 0, 0, 0)) or not np.allclose(m.site_quat[site], (1, 0, 0, 0)):
        raise ValueError("the free-flight step needs the rotor sites aligned with the body")
    r = np.zeros(3)
    mujoco.mju_rotVecQuat(r, m.site_pos[site], quat)
    return r + pos


@njit
def freeflight_step(qpos, qvel, act, a0, ctrl, c0, xfrc, p, sens, gyro, acc, xmat) -> None:
    """One ``mj_step`` of the free vehicle (see the module docstring); in place.

    ``act[a0 + j]`` and ``ctrl[c0 + j]`` are rotor j's; ``xfrc`` the body's applied wrench
    (force, torque; world frame); ``sens`` and ``xmat`` get the sensors and the rotation at
    the state before the step, as ``mj_step`` leaves them.
    """
    qw, qx, qy, qz = qpos[3], qpos[4], qpos[5], qpos[6]
    nq = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    qw, qx, qy, qz = qw / nq, qx / nq, qy / nq, qz / nq
    r00 = qw * qw + qx * qx - qy * qy - qz * qz
    r11 = qw * qw - qx * qx + qy * qy - qz * qz
    r22 = qw * qw - qx * qx - qy * qy + qz * qz
    r01, r10 = 2 * (qx * qy - qw * qz), 2 * (qx * qy + qw * qz)
    r02, r20 = 2 * (qx * qz + qw * qy), 2 * (qx * qz - qw * qy)
    r12, r21 = 2 * (qy * qz - qw * qx), 2 * (qy * qz + qw * qx)
    xmat[0], xmat[1], xmat[2] = r00, r01, r02
    xmat[3], xmat[4], xmat[5] = r10, r11, r12
    xmat[6], xmat[7], xmat[8] = r20, r21, r22
    fx = fy = fz = tx = ty = tz = 0.0
    for j in range(4):
        f = act[a0 + j]
        g = P_GEAR + 6 * j
        s = P_SITE + 3 * j
        gx, gy, gz = f * p[g], f * p[g + 1], f * p[g + 2]
        fx += gx
        fy += gy
        fz += gz
        tx += f * p[g + 3] + p[s + 1] * gz - p[s + 2] * gy
        ty += f * p[g + 4] + p[s + 2] * gx - p[s] * gz
        tz += f * p[g + 5] + p[s] * gy - p[s + 1] * gx
    # the external torque into the body frame
    ex, ey, ez = xfrc[3], xfrc[4], xfrc[5]
    tx += r00 * ex + r10 * ey + r20 * ez
    ty += r01 * ex + r11 * ey + r21 * ez
    tz += r02 * ex + r12 * ey + r22 * ez
    m = p[P_MASS]
    ax = (r00 * fx + r01 * fy + r02 * fz + xfrc[0]) / m + p[P_G]
    ay = (r10 * fx + r11 * fy + r12 * fz + xfrc[1]) / m + p[P_G + 1]
    az = (r20 * fx + r21 * fy + r22 * fz + xfrc[2]) / m + p[P_G + 2]
    wx, wy, wz = qvel[3], qvel[4], qvel[5]
    ix, iy, iz = p[P_I], p[P_I + 1], p[P_I + 2]
    hx, hy, hz = ix * wx, iy * wy, iz * wz
    dwx = (tx - (wy * hz - wz * hy)) / ix
    dwy = (ty - (wz * hx - wx * hz)) / iy
    dwz = (tz - (wx * hy - wy * hx)) / iz
    sens[gyro], sens[gyro + 1], sens[gyro + 2] = wx, wy, wz
    bx, by, bz = ax - p[P_G], ay - p[P_G + 1], az - p[P_G + 2]
    sens[acc] = r00 * bx + r10 * by + r20 * bz
    sens[acc + 1] = r01 * bx + r11 * by + r21 * bz
    sens[acc + 2] = r02 * bx + r12 * by + r22 * bz
    dt = p[P_DT]
    for j in range(4):
        c = min(max(ctrl[c0 + j], p[P_CLO + j]), p[P_CHI + j])
        tau = p[P_TAU + j]
        act[a0 + j] += (c - act[a0 + j]) / tau * tau * (1.0 - math.exp(-dt / tau))
    qvel[0] += dt * ax
    qvel[1] += dt * ay
    qvel[2] += dt * az
    wx += dt * dwx
    wy += dt * dwy
    wz += dt * dwz
    qvel[3], qvel[4], qvel[5] = wx, wy, wz
    qpos[0] += dt * qvel[0]
    qpos[1] += dt * qvel[1]
    qpos[2] += dt * qvel[2]
    _integrate_quat(qpos, wx, wy, wz, dt)


@njit
def _integrate_quat(qpos, wx, wy, wz, dt) -> None:
    """``mju_quatIntegrate``: the quaternion rotated by ``w dt`` in the body frame."""
    qw, qx, qy, qz = qpos[3], qpos[4], qpos[5], qpos[6]
    nq = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    qw, qx, qy, qz = qw / nq, qx / nq, qy / nq, qz / nq
    wn = math.sqrt(wx * wx + wy * wy + wz * wz)
    if wn < 1e-15:
        cw, sx, sy, sz = 1.0, 0.0, 0.0, 0.0
    else:
        half = 0.5 * wn * dt
        sn = math.sin(half) / wn
        cw, sx, sy, sz = math.cos(half), wx * sn, wy * sn, wz * sn
    nw = qw * cw - qx * sx - qy * sy - qz * sz
    nx = qw * sx + qx * cw + qy * sz - qz * sy
    ny = qw * sy - qx * sz + qy * cw + qz * sx
    nz = qw * sz + qx * sy - qy * sx + qz * cw
    nn = math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
    qpos[3], qpos[4], qpos[5], qpos[6] = nw / nn, nx / nn, ny / nn, nz / nn
