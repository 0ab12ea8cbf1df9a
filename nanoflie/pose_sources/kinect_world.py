"""What the simulated Kinect adds to the world: its camera, the marker and the clutter objects.

:func:`prepare_kinect_mjcf` runs before the world is compiled (the Kinect source's
``prepare_mjcf``); the clutter objects are MuJoCo mocap bodies that the simulated depth stream
moves along their tracks (:func:`track_position`) before each render.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from nanoflie.core.errors import ScenarioError
from nanoflie.scenario.kinect_source import KinectSourceOptions, scaled_intrinsics
from nanoflie.sim.sensors.kinect import add_kinect

if TYPE_CHECKING:
    from nanoflie.scenario import Scenario

CAMERA = "kinect"
CLUTTER_PREFIX = "kinect_clutter"


def track_position(track: tuple[tuple[float, float, float, float], ...], t: float) -> np.ndarray:
    """Linear interpolation of (t, x, y, z) waypoints, held outside their time span."""
    a = np.asarray(track, float).reshape(-1, 4)
    return np.array([np.interp(t, a[:, 0], a[:, i]) for i in (1, 2, 3)])


def prepare_kinect_mjcf(scenario: Scenario, mjcf_root: Any) -> None:
    """Add the Kinect camera, the optional marker and the clutter of ``pose_source.kinect``."""
    o: KinectSourceOptions = scenario.pose_source.kinect
    add_kinect(mjcf_root, o.mount, o.height_m, o.xy_m, name=CAMERA, intrinsics=scaled_intrinsics(o))
    if o.marker.size_m > 0.0:
        _add_marker(mjcf_root, o)
    for i, obj in enumerate(o.clutter):
        body = mjcf_root.worldbody.add(
            "body",
            name=f"{CLUTTER_PREFIX}{i}",
            mocap="true",
            pos=list(track_position(obj.track, 0.0)),
        )
        size = [obj.size_m[0]] if obj.shape == "sphere" else list(obj.size_m)
        body.add(
            "geom",
            type=obj.shape,
            size=size,
            contype=0,
            conaffinity=0,
            density=0.0,
            rgba=list(obj.rgba),
        )


def _add_marker(mjcf_root: Any, o: KinectSourceOptions) -> None:
    base = mjcf_root.find("body", "cf/base")
    if base is None:
        raise ScenarioError(
            "the vehicle model has no body 'cf/base' for the marker",
            key="pose_source.kinect.marker",
        )
    h = 0.5 * o.marker.size_m
    base.add(
        "geom",
        name="kinect_marker",
        type="box",
        size=[h, h, h],
        pos=list(o.marker.offset_m),
        contype=0,
        conaffinity=0,
        mass=0.0,
        rgba=[0.95, 0.95, 0.92, 1.0],
    )


def clutter_mocap_ids(model: Any, n: int) -> list[int]:
    """The mocap indices of the ``n`` clutter bodies in a compiled model."""
    import mujoco

    ids = []
    for i in range(n):
        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"{CLUTTER_PREFIX}{i}")
        ids.append(int(model.body_mocapid[bid]))
    return ids
