"""The compiled MuJoCo world: a room with a vehicle, and the indices the simulator needs."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import mujoco
import numpy as np

from nanoflie.config import bounded


@dataclass(frozen=True)
class WorldOptions:
    room: Literal["mocap_lab", "office"] = "mocap_lab"
    physics_dt: float = bounded(0.002, 0.0005, 0.004, "must divide the firmware rate loop")
    start_p: tuple[float, float, float] = (0.0, 0.0, 0.0)
    start_yaw_deg: float = bounded(0.0, -180.0, 180.0)
    extras: tuple[str, ...] = field(default_factory=tuple)  # e.g. ("kinect_ceiling",)


class World:
    """Owns ``model`` and ``data`` and names the vehicle's parts by index."""

    def __init__(
        self,
        vehicle_model: str,
        options: WorldOptions,
        mjcf_root=None,
        motor_time_constant_s: float | None = None,
    ):
        from nanoflie import models

        self.options = options
        if mjcf_root is None:
            mjcf_root = models.build_world(
                vehicle_model,
                options.room,
                start_pos=options.start_p,
                start_yaw_rad=np.deg2rad(options.start_yaw_deg),
                timestep=options.physics_dt,
            )
        self.mjcf_root = mjcf_root
        if motor_time_constant_s is not None:
            # First-order motor lag as MuJoCo actuator dynamics (exact integration, no Python cost).
            for act in mjcf_root.find_all("actuator"):
                if act.name and act.name.startswith("thrust"):
                    act.dyntype = "filterexact"
                    act.dynprm = [motor_time_constant_s]
        xml = mjcf_root.to_xml_string()
        self.model = mujoco.MjModel.from_xml_string(xml, mjcf_root.get_assets())
        self.model.opt.timestep = options.physics_dt
        self.data = mujoco.MjData(self.model)
        m = self.model
        body_name = models.vehicle_body_name()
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
            self._id(mujoco.mjtObj.mjOBJ_ACTUATOR, f"cf/thrust{i}") for i in range(1, 5)
        ]
        gyro = self._id(mujoco.mjtObj.mjOBJ_SENSOR, "cf/gyro")
        acc = self._id(mujoco.mjtObj.mjOBJ_SENSOR, "cf/accel")
        self.gyro_adr = int(m.sensor_adr[gyro])
        self.acc_adr = int(m.sensor_adr[acc])
        self.vehicle_mass = float(m.body_subtreemass[self.vehicle_body])
        rotor_site = self._id(mujoco.mjtObj.mjOBJ_SITE, "cf/rotor1")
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
        self.bounds_lo, self.bounds_hi = models.room_bounds(options.room)

    @staticmethod
    def _in_subtree(m: mujoco.MjModel, body: int, root: int) -> bool:
        while body > 0:
            if body == root:
                return True
            body = int(m.body_parentid[body])
        return body == root

    def set_vehicle_mass(self, mass_kg: float) -> None:
        """Scale the vehicle's mass and inertia (e.g. the camera payload taken off)."""
        base = self._id(mujoco.mjtObj.mjOBJ_BODY, "cf/base")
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
