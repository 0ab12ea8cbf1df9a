"""The world: a room with a vehicle on a free joint, world options, lights and cameras.

``start_pos`` is where the vehicle stands: with z = 0 it rests on its legs (or the camera
holder) on the floor. The body origin (IMU, centre of mass) is then
``vehicle_spec(vehicle).rest_height_m`` above ``start_pos``; see :func:`vehicle_rest_height`.

Bodies: the free body ``cf/`` (the attachment frame, massless) carries the welded body
``cf/base`` with the explicit mass and inertia, so ``body_subtreemass`` of ``cf/`` is the vehicle
mass and ``body_inertia`` of ``cf/base`` its principal inertia in body axes.

A swarm world (``starts`` with two or more positions) holds one such vehicle per start, named
``cf0/``, ``cf1/``, ... (:func:`vehicle_prefixes`) instead of ``cf/``; a one-vehicle world is
built exactly as without ``starts``.

The chase camera uses ``mode="trackcom"`` in the worldbody: it follows the centre of mass of all
moving bodies, i.e. the vehicle. Static scenery must therefore stay massless or directly in the
worldbody (as all room geoms are); a separate static body with massive geoms would pull it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from dm_control import mjcf

from nanoflie.core.constants import GRAVITY_M_S2
from nanoflie.models.rooms import build_room, room_spec
from nanoflie.models.specs import vehicle_spec
from nanoflie.models.vehicle import build_vehicle

VEHICLE_MODEL = "cf"


@dataclass(frozen=True)
class WorldOptions:
    """Physics and rendering options of the world."""

    gravity_m_s2: float = GRAVITY_M_S2
    offscreen_px: tuple[int, int] = (1600, 1200)
    chase_offset_m: tuple[float, float, float] = (-0.45, -0.25, 0.22)
    """Chase camera position relative to the vehicle (world axes; it follows the vehicle)."""
    overview_inset_m: float = 0.35
    """Overview camera distance from the walls and the ceiling, in a corner of the room."""
    overview_target_m: tuple[float, float, float] = (0.0, 0.0, 0.8)
    znear_m: float = 0.002
    """Near clipping plane: the onboard camera sees parts of the vehicle 5 mm away."""


WORLD_OPTIONS = WorldOptions()


def vehicle_body_name() -> str:
    """MuJoCo name of the vehicle's free body (the attachment frame) in a compiled world."""
    return f"{VEHICLE_MODEL}/"


def vehicle_prefixes(count: int = 1) -> tuple[str, ...]:
    """The name prefix of each vehicle in a world of ``count``: ``cf/`` alone, else ``cf0/``..."""
    if count < 1:
        raise ValueError(f"a world holds at least one vehicle, got {count}")
    if count == 1:
        return (vehicle_body_name(),)
    return tuple(f"{VEHICLE_MODEL}{i}/" for i in range(count))


def vehicle_rest_height(vehicle: str) -> float:
    """Height (m) of the vehicle's body origin above the floor when it stands on the floor."""
    return vehicle_spec(vehicle).rest_height_m


def look_at_xyaxes(p_CinW: Sequence[float], target_W: Sequence[float]) -> tuple[float, ...]:
    """MuJoCo camera ``xyaxes`` that point a camera at ``p_CinW`` towards ``target_W``.

    MuJoCo cameras look along their -z axis with x right and y up; world Z stays up in the image.
    """
    f = np.asarray(target_W, float) - np.asarray(p_CinW, float)
    f /= np.linalg.norm(f)
    x = np.cross(f, [0.0, 0.0, 1.0])
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("look_at_xyaxes: the camera looks straight up or down; move the target")
    x /= np.linalg.norm(x)
    y = np.cross(x, f)
    return tuple(float(v) for v in (*x, *y))


def _set_options(
    root: mjcf.RootElement, timestep: float, opts: WorldOptions, size_m: Sequence[float]
) -> None:
    root.option.timestep = timestep
    root.option.gravity = (0.0, 0.0, -opts.gravity_m_s2)
    root.visual.quality.shadowsize = 0
    root.visual.get_children("global").offwidth = opts.offscreen_px[0]
    root.visual.get_children("global").offheight = opts.offscreen_px[1]
    # MuJoCo scales znear / zfar by the model extent: fix the extent to the room's half diagonal.
    extent = 0.5 * float(np.linalg.norm(size_m))
    root.statistic.extent = extent
    root.statistic.center = (0.0, 0.0, 0.5 * size_m[2])
    root.visual.map.znear = opts.znear_m / extent
    root.visual.map.zfar = 2.5


def build_world(
    vehicle: str = "crazyflie1_camera",
    room: str = "mocap_lab",
    *,
    start_pos: Sequence[float] = (0.0, 0.0, 0.0),
    start_yaw_rad: float = 0.0,
    timestep: float = 0.002,
    options: WorldOptions = WORLD_OPTIONS,
    starts: Sequence[Sequence[float]] | None = None,
) -> mjcf.RootElement:
    """Room ``room`` with vehicle ``vehicle`` standing at ``start_pos`` (z = 0: on the floor).

    ``starts``: one vehicle standing at each of these positions instead (a swarm, prefixes
    :func:`vehicle_prefixes`); the chase camera starts on the first. Compile with
    ``mjcf.Physics.from_mjcf_model(root)`` or
    ``mujoco.MjModel.from_xml_string(root.to_xml_string(), root.get_assets())``.
    """
    if not timestep > 0.0:
        raise ValueError(f"timestep must be > 0 s, got {timestep}")
    spec = vehicle_spec(vehicle)
    rspec = room_spec(room)
    points = [start_pos] if starts is None else list(starts)
    root = build_room(room)
    _set_options(root, timestep, options, rspec.size_m)
    rest = np.array([0.0, 0.0, spec.rest_height_m])
    p_BinW = np.asarray(points[0], float).reshape(3) + rest  # the first vehicle's
    half_yaw = 0.5 * float(start_yaw_rad)
    for k, prefix in enumerate(vehicle_prefixes(len(points))):
        model = build_vehicle(vehicle)
        model.model = prefix[:-1]
        frame = root.attach(model)
        frame.pos = np.asarray(points[k], float).reshape(3) + rest
        frame.quat = (np.cos(half_yaw), 0.0, 0.0, np.sin(half_yaw))
        frame.add("freejoint")
    p_chase = p_BinW + np.asarray(options.chase_offset_m)
    root.worldbody.add("camera", name="chase", mode="trackcom", pos=p_chase,
                       xyaxes=look_at_xyaxes(p_chase, p_BinW), fovy=45.0)
    lx, ly, lz = rspec.size_m
    d = options.overview_inset_m
    p_over = (-0.5 * lx + d, -0.5 * ly + d, lz - d)
    root.worldbody.add("camera", name="overview", mode="fixed", pos=p_over,
                       xyaxes=look_at_xyaxes(p_over, options.overview_target_m), fovy=70.0)
    return root
