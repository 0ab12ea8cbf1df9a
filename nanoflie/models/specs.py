"""Frozen specifications of the vehicles (mass, inertia, geometry), one per vehicle.

Sources (see ``docs/facts.md``, "Vehicle models"):

- ``crazyflie1_camera``: the thesis system. Crazyflie 1 (18.46 g, 85 mm motor-to-motor, 6x15 mm
  motors, 45 mm propellers, thesis sec. 3.2) with the 6.32 g PAL camera payload (camera, 5 V
  regulator, 5.8 GHz transmitter, 3D-printed holder that doubles as landing gear, sec. 3.3.4),
  25.53 g flying (Table 7.1). The inertia is Foerster's CF2 figure raised a little for the payload
  hanging under the body (no published measurement): diag(18, 18, 32) e-6 kg m^2.
- ``crazyflie21``: Crazyflie 2.1, 29 g and arm 46 mm (firmware ``platform_defaults_cf2.h``),
  inertia diag(16.6, 16.6, 29.3) e-6 kg m^2 (Foerster 2015), with a small camera deck on top.

Body frame B: X forward, Y left, Z up, origin at the IMU in the middle of the PCB, which is also
the centre of mass (the thesis measured a negligible payload CoM shift, fig. 7.1). Motors follow
the firmware's X numbering: M1 front-right, M2 rear-right, M3 rear-left, M4 front-left.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MOTOR_ANGLES_DEG: tuple[float, float, float, float] = (-45.0, -135.0, 135.0, 45.0)
"""Azimuth of M1..M4 in the body frame, from +X towards +Y (M1 front-right ... M4 front-left)."""

MOTOR_SPIN: tuple[int, int, int, int] = (1, -1, 1, -1)
"""+1 = counter-clockwise seen from above (M1, M3), -1 = clockwise (M2, M4)."""

YAW_TORQUE_PER_THRUST_M = 0.005964552
"""Rotor reaction torque about its axis per newton of thrust (Förster 2015). A rotor spinning
counter-clockwise pushes the body clockwise: the yaw gear of thrust actuator i is
``-MOTOR_SPIN[i] * YAW_TORQUE_PER_THRUST_M``."""


def yaw_gear(torque_per_thrust_m: float = YAW_TORQUE_PER_THRUST_M) -> tuple[float, ...]:
    """The yaw (6th) gear entry of thrust actuators M1..M4: reaction torque per newton."""
    return tuple(-float(s) * torque_per_thrust_m for s in MOTOR_SPIN)


@dataclass(frozen=True)
class ContactSpec:
    """Collision properties of the vehicle's few collision geoms."""

    friction: tuple[float, float, float] = (0.9, 0.005, 0.0001)
    """Sliding, torsional and rolling friction (plastic / nylon on a floor)."""
    solref: tuple[float, float] = (0.01, 1.0)
    """Contact time constant (s) and damping ratio: stiff, critically damped landings."""


@dataclass(frozen=True)
class VehicleSpec:
    """Everything ``build_vehicle`` needs; lengths in metres, masses in kg."""

    name: str
    mass_kg: float
    inertia_kg_m2: tuple[float, float, float]
    arm_m: float
    """Distance from the body origin to each rotor axis."""
    rotor_z_m: float
    """Height of the rotor (propeller) plane above the body origin."""
    prop_radius_m: float
    motor_radius_m: float
    motor_length_m: float
    motor_top_z_m: float
    """Top of the motor can; the can hangs down from there (CF1: standing in a PCB ring, mostly
    above the board; CF2: in a plastic mount whose leg reaches down to ``leg_bottom_z_m``)."""
    pcb_half_m: tuple[float, float, float]
    """Half sizes of the central PCB square."""
    arm_width_m: float
    battery_half_m: tuple[float, float, float]
    battery_z_m: float
    """Centre height of the battery (negative: under the PCB)."""
    leg_bottom_z_m: float
    """Lowest collision point (legs or camera holder); the vehicle rests on it."""
    camera_pos_m: tuple[float, float, float]
    """Optical centre of the PAL camera (``cf/pal``) in the body frame."""
    camera_fovy_deg: float
    thrust_max_n: float
    camera_under: bool
    """True: camera under the body in a holder (thesis); False: camera deck on top."""
    contact: ContactSpec = ContactSpec()

    @property
    def rest_height_m(self) -> float:
        """Height of the body origin above the floor when the vehicle rests on it."""
        return -self.leg_bottom_z_m

    def rotor_positions_B(self) -> np.ndarray:
        """(4, 3) rotor hub positions M1..M4 in the body frame (metres)."""
        ang = np.deg2rad(np.asarray(MOTOR_ANGLES_DEG))
        return np.stack(
            [self.arm_m * np.cos(ang), self.arm_m * np.sin(ang), np.full(4, self.rotor_z_m)], 1
        )


CRAZYFLIE1_CAMERA = VehicleSpec(
    name="crazyflie1_camera",
    mass_kg=0.02553,
    inertia_kg_m2=(1.8e-5, 1.8e-5, 3.2e-5),
    arm_m=0.0425,
    rotor_z_m=0.0155,
    prop_radius_m=0.0225,
    motor_radius_m=0.003,
    motor_length_m=0.015,
    motor_top_z_m=0.013,
    pcb_half_m=(0.0145, 0.0145, 0.0008),
    arm_width_m=0.0065,
    battery_half_m=(0.0145, 0.0085, 0.0035),
    battery_z_m=0.0043,
    leg_bottom_z_m=-0.0185,
    camera_pos_m=(0.0105, 0.0, -0.0095),
    camera_fovy_deg=115.0,
    thrust_max_n=0.3,
    camera_under=True,
)

CRAZYFLIE21 = VehicleSpec(
    name="crazyflie21",
    mass_kg=0.029,
    inertia_kg_m2=(16.6e-6, 16.6e-6, 29.3e-6),
    arm_m=0.046,
    rotor_z_m=0.0115,
    prop_radius_m=0.0234,
    motor_radius_m=0.0035,
    motor_length_m=0.016,
    motor_top_z_m=0.0085,
    pcb_half_m=(0.0165, 0.0165, 0.0008),
    arm_width_m=0.006,
    battery_half_m=(0.0155, 0.0095, 0.0035),
    battery_z_m=0.0045,
    leg_bottom_z_m=-0.0125,
    camera_pos_m=(0.0190, 0.0, 0.0145),
    camera_fovy_deg=115.0,
    thrust_max_n=0.3,
    camera_under=False,
)

VEHICLE_SPECS: dict[str, VehicleSpec] = {s.name: s for s in (CRAZYFLIE1_CAMERA, CRAZYFLIE21)}
VEHICLES: tuple[str, ...] = ("crazyflie1_camera", "crazyflie21")


def vehicle_spec(name: str) -> VehicleSpec:
    """The spec of a vehicle; raises ValueError listing the allowed names."""
    try:
        return VEHICLE_SPECS[name]
    except KeyError:
        raise ValueError(f"unknown vehicle {name!r}; choose one of {', '.join(VEHICLES)}") from None
