"""The compiled MuJoCo world: a room with a vehicle, and the indices the simulator needs.

A swarm world holds several vehicles (``cf0/``, ``cf1/``, ...: ``models.vehicle_prefixes``);
a :class:`World` names one of them (``prefix``), and :meth:`World.for_vehicle` gives the view
of another one on the same ``model`` and ``data``.
"""

from __future__ import annotations

import copy
from collections.abc import Callable

import mujoco
import numpy as np

from nanoflie.sim.options import WorldOptions


def _set_motor_lag(mjcf_root, time_constant_s: float) -> None:
    """First-order motor lag as MuJoCo actuator dynamics (exact integration, no Python cost)."""
    for act in mjcf_root.find_all("actuator"):
        if act.name and act.name.startswith("thrust"):
            act.dyntype = "filterexact"
            act.dynprm = [time_constant_s]


class World:
    """Owns ``model`` and ``data`` and names the vehicle's parts by index."""

    def __init__(
        self,
        vehicle_model: str,
        options: WorldOptions,
        mjcf_root=None,
        motor_time_constant_s: float | None = None,
        prefix: str | None = None,
    ):
        from nanoflie.models.rooms import room_bounds
        from nanoflie.models.world import build_world, vehicle_body_name

        self.options = options
        self.prefix = prefix or vehicle_body_name()  # the vehicle's names: cf/..., cf0/...
        if mjcf_root is None:
            mjcf_root = build_world(
                vehicle_model,
                options.room,
                start_pos=options.start_p,
                start_yaw_rad=np.deg2rad(options.start_yaw_deg),
                timestep=options.physics_dt,
            )
        self.mjcf_root = mjcf_root
        if motor_time_constant_s is not None:
            _set_motor_lag(mjcf_root, motor_time_constant_s)
        xml = mjcf_root.to_xml_string()
        self.model = mujoco.MjModel.from_xml_string(xml, mjcf_root.get_assets())
        self.model.opt.timestep = options.physics_dt
        self.data = mujoco.MjData(self.model)
        # Set by a vehicle on the compiled path (nanoflie.sim.fast_step), which leaves MuJoCo's
        # derived data (body poses, contacts) to be recomputed when someone reads them.
        self.resync_hook: Callable[[], None] | None = None
        # What depends on the compiled world alone (not on a vehicle's state), computed once by
        # whoever needs it: the contact gate's geometry, the free-flight step's checks.
        self.cache: dict = {}
        self._index_vehicle(self.prefix)
        self._measure_rotors()
        self.bounds_lo, self.bounds_hi = room_bounds(options.room)

    def sync(self) -> None:
        """Bring ``data``'s derived quantities up to date before reading them (rendering)."""
        if self.resync_hook is not None:
            self.resync_hook()

    def for_vehicle(self, prefix: str) -> World:
        """The same compiled world (``model``, ``data``), naming the vehicle ``prefix``."""
        other = copy.copy(self)
        other.prefix = prefix
        other.cache = {}
        other._index_vehicle(prefix)
        other._measure_rotors()
        return other

    def _index_vehicle(self, body_name: str) -> None:
        """The vehicle's body, force body, joint addresses, actuators, IMU sensors and mass."""
        m = self.model
        self.vehicle_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body_name)
        if self.vehicle_body < 0:
            raise RuntimeError(f"vehicle body {body_name!r} not found in the compiled world")
        # External forces (drag, wind, disturbance torques) go on the body that carries the
        # mass: MuJoCo applies xfrc_applied at a body's xipos, and the massless free-joint root
        # gets an ipos equal to its spawn position, which would add a lever arm of that length.
        sub = [b for b in range(m.nbody) if self._in_subtree(m, b, self.vehicle_body)]
        self.vehicle_force_body = max(sub, key=lambda b: float(m.body_mass[b]))
        jnt = m.body_jntadr[self.vehicle_body]
        self.qpos_adr = int(m.jnt_qposadr[jnt])
        self.qvel_adr = int(m.jnt_dofadr[jnt])
        self.thrust_actuators = [
            self._id(mujoco.mjtObj.mjOBJ_ACTUATOR, f"{body_name}thrust{i}") for i in range(1, 5)
        ]
        gyro = self._id(mujoco.mjtObj.mjOBJ_SENSOR, f"{body_name}gyro")
        acc = self._id(mujoco.mjtObj.mjOBJ_SENSOR, f"{body_name}accel")
        self.gyro_adr = int(m.sensor_adr[gyro])
        self.acc_adr = int(m.sensor_adr[acc])
        self.vehicle_mass = float(m.body_subtreemass[self.vehicle_body])

    def _measure_rotors(self) -> None:
        """The rotor plane's height offsets, from the spawn pose (runs ``mj_forward``)."""
        m = self.model
        rotor_site = self._id(mujoco.mjtObj.mjOBJ_SITE, f"{self.prefix}rotor1")
        mujoco.mj_forward(m, self.data)
        self.rotor_height_offset = float(
            self.data.site_xpos[rotor_site][2] - self.data.xpos[self.vehicle_body][2]
        )
        # Height of the rotor plane above the floor = body z + offset; the gain needs z_rotor.
        self.rotor_height_offset = -self.rotor_height_offset
        # Height of the rotor plane above the centre of mass, in the body frame (rotor drag).
        self.rotor_arm_m = float(
            self.data.site_xpos[rotor_site][2] - self.data.xipos[self.vehicle_force_body][2]
        )

    @staticmethod
    def _in_subtree(m: mujoco.MjModel, body: int, root: int) -> bool:
        while body > 0:
            if body == root:
                return True
            body = int(m.body_parentid[body])
        return body == root

    def set_vehicle_mass(self, mass_kg: float) -> None:
        """Scale the vehicle's mass and inertia (e.g. the camera payload taken off)."""
        base = self._id(mujoco.mjtObj.mjOBJ_BODY, f"{self.prefix}base")
        m = self.model
        scale = mass_kg / float(m.body_subtreemass[self.vehicle_body])
        m.body_mass[base] *= scale
        m.body_inertia[base] *= scale
        mujoco.mj_setConst(m, self.data)
        self.vehicle_mass = float(m.body_subtreemass[self.vehicle_body])

    def _id(self, kind, name: str) -> int:
        i = mujoco.mj_name2id(self.model, kind, name)
        if i < 0:
            raise RuntimeError(f"{name!r} not found in the compiled world")
        return i


class ContactGate:
    """Skips MuJoCo's collision detection while the vehicle cannot be touching anything.

    Collision detection costs about half of an airborne ``mj_step`` even when nothing is near.
    The gate keeps the world's static collision geometry as half-spaces (planes) and boxes
    (world-frame AABBs), and the vehicle as a bounding sphere. When the clearance between them
    exceeds ``margin_m``, contacts are switched off until the vehicle could have closed the gap
    at ``|v| + speed_margin_m_s``; then it checks again. No contact that could happen is
    skipped, so the flight is the same as with contacts always on. Worlds with moving
    collidable bodies (mocap clutter) keep contacts on.
    """

    def __init__(
        self,
        world: World,
        margin_m: float = 0.03,
        speed_margin_m_s: float = 3.0,
        state: np.ndarray | None = None,
    ):
        m = world.model
        self.model = m
        self.margin_m = margin_m
        self.speed_margin_m_s = speed_margin_m_s
        geometry = world.cache.get("contact_gate")
        if geometry is None:
            geometry = world.cache["contact_gate"] = _gate_geometry(world)
        self.enabled, self.plane_n, self.plane_p, self.box_lo, self.box_hi, self.radius_m = geometry
        # A shared model may still have contacts off from an earlier vehicle's gate (an env's
        # previous episode): start from contacts on, as this gate believes.
        m.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        # contacts off (0/1), the next check's time: a float pair a compiled loop may share
        self.s = np.zeros(2) if state is None else state
        self._off = False
        self._recheck_t = -1.0

    _off = property(lambda self: self.s[0] != 0.0, lambda self, x: self.s.__setitem__(0, x))
    _recheck_t = property(lambda self: float(self.s[1]), lambda self, x: self.s.__setitem__(1, x))

    def clearance(self, p: np.ndarray) -> float:
        """Distance from ``p`` (the vehicle origin) to the nearest static collision geometry."""
        best = np.inf
        if len(self.plane_n):
            best = float(np.min(np.einsum("ij,ij->i", self.plane_n, p - self.plane_p)))
        if len(self.box_lo):
            gap = np.maximum(np.maximum(self.box_lo - p, p - self.box_hi), 0.0)
            best = min(best, float(np.sqrt(np.min(np.einsum("ij,ij->i", gap, gap)))))
        return best

    def update(self, t: float, p: np.ndarray, speed: float, period_s: float) -> None:
        """Call every ``period_s`` with the vehicle origin and speed (m/s)."""
        if not self.enabled or t < self._recheck_t:
            return
        free = self.clearance(p) - self.radius_m - self.margin_m
        opt = self.model.opt
        # Time the vehicle needs to close the gap at a bounded speed; the next check may come
        # up to one period late, so that period is taken off (and the wait is capped, so the
        # speed bound holds even under full acceleration).
        horizon = free / (speed + self.speed_margin_m_s) - period_s
        if horizon > 0.0:
            if not self._off:
                opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
                self._off = True
            self._recheck_t = t + min(horizon, 0.1)
        else:
            if self._off:
                opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
                self._off = False
            self._recheck_t = t


def _gate_geometry(world: World) -> tuple:
    """The contact gate's view of ``world`` (its state as ``world.data`` holds it): whether
    the gate can work (no other collidable bodies), the static planes (normals, points), the
    static boxes (world-frame AABB corners) and the vehicle's bounding radius about its root."""
    m, d = world.model, world.data
    collide = (m.geom_contype | m.geom_conaffinity) > 0
    body = m.geom_bodyid
    vehicle = np.array([World._in_subtree(m, int(b), world.vehicle_body) for b in body])
    others = collide & ~vehicle & (body != 0)
    static = np.flatnonzero(collide & (body == 0))
    planes = static[m.geom_type[static] == mujoco.mjtGeom.mjGEOM_PLANE]
    boxes = static[m.geom_type[static] != mujoco.mjtGeom.mjGEOM_PLANE]
    plane_n = np.array([d.geom_xmat[g].reshape(3, 3)[:, 2] for g in planes]).reshape(-1, 3)
    plane_p = np.array([d.geom_xpos[g] for g in planes]).reshape(-1, 3)
    lo, hi = [], []
    for g in boxes:
        R = d.geom_xmat[g].reshape(3, 3)
        c = d.geom_xpos[g] + R @ m.geom_aabb[g, :3]
        h = np.abs(R) @ m.geom_aabb[g, 3:]
        lo.append(c - h)
        hi.append(c + h)
    # Bounding sphere of the vehicle's collision geoms about its root body's origin.
    xpos = d.xpos[world.vehicle_body]
    vg = np.flatnonzero(collide & vehicle)
    radius = float(
        max((np.linalg.norm(d.geom_xpos[g] - xpos) + m.geom_rbound[g] for g in vg), default=0.1)
    )
    box_lo, box_hi = np.array(lo).reshape(-1, 3), np.array(hi).reshape(-1, 3)
    return not bool(others.any()), plane_n, plane_p, box_lo, box_hi, radius
