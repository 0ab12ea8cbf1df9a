"""MJCF models of the Crazyflie vehicles, built with ``dm_control.mjcf``.

The model is named ``"cf"``, so once attached to a room every name gets the prefix ``cf/``:
site ``cf/imu`` (body origin, X forward, Y left, Z up), sensors ``cf/gyro`` and ``cf/accel``,
rotor sites ``cf/rotor1..4`` (firmware X numbering), thrust actuators ``cf/thrust1..4``
(ctrl = thrust along the rotor axis in newtons, with the rotor's reaction torque about that
axis as the yaw gear, :func:`~nanoflie.models.specs.yaw_gear`) and the PAL camera ``cf/pal``.

Mass and inertia are explicit on the base body (``inertial``), taken from the vehicle's
:class:`~nanoflie.models.specs.VehicleSpec`; every visual geom is massless and does not
collide. A handful of simple geoms (body box, four motor pods, landing points) collide.
"""

from __future__ import annotations

import numpy as np
from dm_control import mjcf

from nanoflie.models.specs import (
    MOTOR_ANGLES_DEG,
    MOTOR_SPIN,
    VehicleSpec,
    vehicle_spec,
    yaw_gear,
)

VISUAL_GROUP = 1
COLLISION_GROUP = 3  # hidden in renders by default

RGBA = {
    "pcb": (0.05, 0.22, 0.12, 1.0),
    "pcb_cf2": (0.04, 0.04, 0.05, 1.0),
    "chip": (0.02, 0.02, 0.02, 1.0),
    "motor": (0.72, 0.72, 0.75, 1.0),
    "mount": (0.92, 0.92, 0.90, 1.0),
    "prop_disc": (0.15, 0.15, 0.15, 0.18),
    "blade": (0.08, 0.08, 0.08, 0.55),
    "hub": (0.1, 0.1, 0.1, 1.0),
    "battery": (0.75, 0.78, 0.82, 1.0),
    "label": (0.85, 0.15, 0.1, 1.0),
    "camera": (0.06, 0.06, 0.07, 1.0),
    "lens": (0.05, 0.1, 0.3, 1.0),
    "holder": (0.93, 0.93, 0.9, 1.0),
    "regulator": (0.1, 0.3, 0.75, 1.0),
    "tx": (0.8, 0.65, 0.25, 1.0),
    "antenna": (0.05, 0.05, 0.05, 1.0),
    "wire_red": (0.8, 0.1, 0.1, 1.0),
    "wire_black": (0.1, 0.1, 0.1, 1.0),
    "led_red": (1.0, 0.1, 0.1, 1.0),
    "led_green": (0.1, 1.0, 0.2, 1.0),
    "header": (0.08, 0.08, 0.08, 1.0),
    "gold": (0.85, 0.7, 0.3, 1.0),
}


def _visual(body: mjcf.Element, name: str, gtype: str, size, rgba_key: str, **kw) -> None:
    body.add("geom", name=name, dclass="visual", type=gtype, size=size, rgba=RGBA[rgba_key], **kw)


def _add_defaults(root: mjcf.RootElement, spec: VehicleSpec) -> None:
    vis = root.default.add("default", dclass="visual")
    vis.geom.set_attributes(contype=0, conaffinity=0, group=VISUAL_GROUP, mass=0.0)
    col = root.default.add("default", dclass="collision")
    col.geom.set_attributes(
        contype=1, conaffinity=1, group=COLLISION_GROUP, mass=0.0, rgba=(1, 0, 0, 0.3),
        friction=spec.contact.friction, solref=spec.contact.solref, condim=3,
    )


def _add_frame(base: mjcf.Element, spec: VehicleSpec) -> None:
    """PCB, arms, motors, propellers and their collision pods."""
    pcb = "pcb" if spec.camera_under else "pcb_cf2"
    hx, hy, hz = spec.pcb_half_m
    _visual(base, "pcb", "box", (hx, hy, hz), pcb)
    _visual(base, "mcu", "box", (0.0035, 0.0035, 0.0005), "chip", pos=(0.004, -0.006, hz + 0.0005))
    _visual(base, "imu_chip", "box", (0.002, 0.002, 0.0005), "chip", pos=(0, 0, -hz - 0.0005))
    r0 = 0.8 * min(hx, hy)
    for i, (ang_deg, spin) in enumerate(zip(MOTOR_ANGLES_DEG, MOTOR_SPIN, strict=True), start=1):
        a = np.deg2rad(ang_deg)
        u = np.array([np.cos(a), np.sin(a)])
        arm_len = spec.arm_m - r0
        c = u * (r0 + 0.5 * arm_len)
        _visual(base, f"arm{i}", "box", (0.5 * arm_len, 0.5 * spec.arm_width_m, hz), pcb,
                pos=(c[0], c[1], 0.0), euler=(0, 0, ang_deg))
        m = u * spec.arm_m
        mr, ml, top = spec.motor_radius_m, spec.motor_length_m, spec.motor_top_z_m
        mount_r = mr + 0.0018
        if spec.camera_under:  # CF1: the motor sits in a ring at the end of the PCB arm
            _visual(base, f"mount{i}", "cylinder", (mount_r, hz), pcb, pos=(m[0], m[1], 0.0))
        else:  # CF2: white plastic motor mount with a leg
            _visual(base, f"mount{i}", "cylinder", (mount_r, 0.5 * (top - spec.leg_bottom_z_m)),
                    "mount", pos=(m[0], m[1], 0.5 * (top + spec.leg_bottom_z_m)))
        _visual(base, f"motor{i}", "cylinder", (mr, 0.5 * ml), "motor",
                pos=(m[0], m[1], top - 0.5 * ml))
        _visual(base, f"shaft{i}", "cylinder", (0.0005, 0.5 * (spec.rotor_z_m - top)), "motor",
                pos=(m[0], m[1], 0.5 * (spec.rotor_z_m + top)))
        _visual(base, f"hub{i}", "cylinder", (0.0025, 0.0012), "hub",
                pos=(m[0], m[1], spec.rotor_z_m))
        _visual(base, f"prop{i}", "cylinder", (spec.prop_radius_m, 0.0003), "prop_disc",
                pos=(m[0], m[1], spec.rotor_z_m))
        blade_yaw = 25.0 + 40.0 * i
        _visual(base, f"blade{i}", "box", (0.95 * spec.prop_radius_m, 0.0028, 0.0004), "blade",
                pos=(m[0], m[1], spec.rotor_z_m + 0.0004), euler=(spin * 8.0, 0, blade_yaw))
        led = "led_red" if i in (1, 4) else "led_green"
        lp = u * (spec.arm_m - mount_r - 0.002)
        _visual(base, f"led{i}", "box", (0.001, 0.0006, 0.0004), led,
                pos=(lp[0], lp[1], hz + 0.0004), euler=(0, 0, ang_deg))
        pod_r = mount_r if not spec.camera_under else mr
        bottom = spec.leg_bottom_z_m if not spec.camera_under else top - ml
        base.add("geom", name=f"pod{i}", dclass="collision", type="capsule", size=(pod_r,),
                 fromto=(m[0], m[1], bottom + pod_r, m[0], m[1], top - pod_r))
    bx, by, bz = spec.battery_half_m
    _visual(base, "battery", "box", (bx, by, bz), "battery", pos=(0, 0, spec.battery_z_m))
    _visual(base, "battery_label", "box", (0.6 * bx, by + 0.0002, 0.6 * bz), "label",
            pos=(0, 0, spec.battery_z_m))
    body_top = spec.battery_z_m + bz
    base.add("geom", name="body_box", dclass="collision", type="box",
             size=(hx, hy, 0.5 * (body_top + hz)), pos=(0, 0, 0.5 * (body_top - hz)))


def _add_camera_under(base: mjcf.Element, spec: VehicleSpec) -> None:
    """Thesis payload: PAL camera in a nylon holder under the body, regulator and transmitter."""
    cx, _, cz = spec.camera_pos_m
    hz = spec.pcb_half_m[2]
    lens_half = 0.0025
    cam_half = (0.0065, 0.0065, 0.0055)
    cam_x = cx - 2 * lens_half - cam_half[0]
    _visual(base, "cam_body", "box", cam_half, "camera", pos=(cam_x, 0, cz))
    _visual(base, "cam_lens", "cylinder", (0.0042, lens_half), "camera",
            pos=(cx - lens_half, 0, cz), euler=(0, 90, 0))
    _visual(base, "cam_glass", "cylinder", (0.003, 0.0002), "lens",
            pos=(cx - 0.0002, 0, cz), euler=(0, 90, 0))
    bottom = spec.leg_bottom_z_m
    plate_z = bottom + 0.0025
    plate_front = cam_x + cam_half[0]  # the plate must not reach in front of the lens
    plate_back = -0.0145
    _visual(base, "holder_plate", "box", (0.5 * (plate_front - plate_back), 0.0125, 0.001),
            "holder", pos=(0.5 * (plate_front + plate_back), 0, plate_z))
    _visual(base, "holder_ring", "cylinder", (0.0048, 0.0013), "holder",
            pos=(cx - 2 * lens_half - 0.001, 0, cz), euler=(0, 90, 0))
    for k, (sx, sy) in enumerate(((1, 1), (1, -1), (-1, -1), (-1, 1))):
        x, y = (plate_front - 0.0012 if sx > 0 else plate_back + 0.0012), 0.0105 * sy
        _visual(base, f"holder_pin{k}", "box", (0.0012, 0.0012, 0.5 * (-hz - plate_z)), "holder",
                pos=(x, y, 0.5 * (-hz + plate_z)))
        base.add("geom", name=f"foot{k}", dclass="collision", type="sphere", size=(0.0015,),
                 pos=(x, y, bottom + 0.0015))
        _visual(base, f"foot_vis{k}", "sphere", (0.0015,), "holder", pos=(x, y, bottom + 0.0015))
    _visual(base, "regulator", "box", (0.0045, 0.0055, 0.0012), "regulator",
            pos=(-0.0085, 0.004, -hz - 0.0014))
    _visual(base, "tx", "box", (0.0065, 0.007, 0.0022), "tx", pos=(-0.0105, -0.002, cz + 0.002))
    _visual(base, "tx_shield", "box", (0.0055, 0.006, 0.0003), "gold",
            pos=(-0.0105, -0.002, cz - 0.0002))
    _visual(base, "antenna", "cylinder", (0.0005,), "antenna",
            fromto=(-0.017, -0.002, cz + 0.002, -0.034, -0.002, cz - 0.004))
    _visual(base, "antenna_tip", "sphere", (0.0018,), "antenna", pos=(-0.034, -0.002, cz - 0.004))
    _visual(base, "wire_vcc", "capsule", (0.0004,), "wire_red",
            fromto=(-0.004, 0.004, -hz - 0.001, cam_x - 0.005, 0.003, cz + 0.003))
    _visual(base, "wire_gnd", "capsule", (0.0004,), "wire_black",
            fromto=(-0.004, 0.0055, -hz - 0.001, cam_x - 0.005, 0.0045, cz + 0.002))


def _add_camera_deck(base: mjcf.Element, spec: VehicleSpec) -> None:
    """Crazyflie 2.1: a small camera deck on the headers, camera at its front edge."""
    cx, _, cz = spec.camera_pos_m
    deck_z = spec.battery_z_m + spec.battery_half_m[2] + 0.0025
    hz = spec.pcb_half_m[2]
    _visual(base, "deck", "box", (0.0125, 0.013, 0.0006), "pcb_cf2", pos=(0.001, 0, deck_z))
    for side in (1, -1):
        _visual(base, f"header{side:+d}", "box", (0.011, 0.0012, 0.5 * (deck_z - hz)), "header",
                pos=(0.001, side * 0.0115, 0.5 * (deck_z + hz)))
    cam_half = (0.004, 0.0045, 0.0035)
    lens_half = 0.002
    cam_x = cx - 2 * lens_half - cam_half[0]
    _visual(base, "cam_body", "box", cam_half, "camera", pos=(cam_x, 0, cz))
    _visual(base, "cam_lens", "cylinder", (0.0032, lens_half), "camera",
            pos=(cx - lens_half, 0, cz), euler=(0, 90, 0))
    _visual(base, "cam_glass", "cylinder", (0.0024, 0.0002), "lens",
            pos=(cx - 0.0002, 0, cz), euler=(0, 90, 0))
    _visual(base, "tx", "box", (0.005, 0.006, 0.0015), "tx", pos=(-0.006, 0, deck_z + 0.0021))
    _visual(base, "antenna", "cylinder", (0.0005,), "antenna",
            fromto=(-0.01, 0, deck_z + 0.002, -0.016, 0, deck_z + 0.022))
    _visual(base, "antenna_tip", "sphere", (0.0015,), "antenna", pos=(-0.016, 0, deck_z + 0.022))


def _add_instruments(root: mjcf.RootElement, base: mjcf.Element, spec: VehicleSpec) -> None:
    imu = base.add("site", name="imu", pos=(0, 0, 0), size=(0.002,), group=COLLISION_GROUP)
    root.sensor.add("gyro", name="gyro", site=imu)
    root.sensor.add("accelerometer", name="accel", site=imu)
    gears = yaw_gear()
    for i, p in enumerate(spec.rotor_positions_B(), start=1):
        site = base.add("site", name=f"rotor{i}", pos=p, size=(0.002,), group=COLLISION_GROUP)
        root.actuator.add(
            "general", name=f"thrust{i}", site=site, gear=(0, 0, 1, 0, 0, gears[i - 1]),
            ctrllimited=True, ctrlrange=(0.0, spec.thrust_max_n),
        )
    base.add("camera", name="pal", pos=spec.camera_pos_m, xyaxes=(0, -1, 0, 0, 0, 1),
             fovy=spec.camera_fovy_deg)


def build_vehicle(name: str) -> mjcf.RootElement:
    """The MJCF model of vehicle ``name`` (one of ``VEHICLES``), model name ``"cf"``.

    The body origin is the IMU (and the centre of mass); the lowest collision point is
    ``vehicle_spec(name).rest_height_m`` below it.
    """
    spec = vehicle_spec(name)
    root = mjcf.RootElement(model="cf")
    _add_defaults(root, spec)
    base = root.worldbody.add("body", name="base")
    base.add("inertial", pos=(0, 0, 0), mass=spec.mass_kg, diaginertia=spec.inertia_kg_m2)
    _add_frame(base, spec)
    if spec.camera_under:
        _add_camera_under(base, spec)
    else:
        _add_camera_deck(base, spec)
    _add_instruments(root, base, spec)
    return root
