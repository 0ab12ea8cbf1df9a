"""Kinect v1 depth sensor: mounting, MJCF camera and a MuJoCo depth rig.

The noise model lives in :mod:`nanoflie.sim.sensors.kinect_noise` (re-exported here):
:func:`apply_kinect_noise` turns a true metric depth image into what a Kinect v1 would report
(random shift, disparity, 9x9 correlation-window validity, projector shadows, axial noise and
1/8 px quantisation, range).

Speed (budget: 10 ms a depth frame, render and noise, on a 2-core CPU): :class:`KinectRig`
renders depth only (no lights or textures), culls the geoms outside the view, uses coarser
built-in meshes where the depth image cannot tell (:func:`depth_tessellation`), and feeds the raw
depth buffer straight to the noise model (the disparity is linear in it).

Frames: the Kinect frame K follows OpenCV (x right, y down, z forward). A MuJoCo camera looks
along its -z axis with y up, so ``R_KtoCam = diag(1, -1, -1)`` and
``R_KtoW = R_CamtoW @ diag(1, -1, -1)``. ``T_KtoW`` is a 4x4 homogeneous transform with
``p_W = T_KtoW @ [p_K, 1]`` (the pose of K in W). MuJoCo's depth buffer, linearised by
``mujoco.Renderer``, is the planar depth along the optical axis (z in K), the quantity a
Kinect reports; the rendering test checks this on a floor plane.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import cv2
import numpy as np

from nanoflie.core.errors import ScenarioError
from nanoflie.core.geometry.kinect_intrinsics import KINECT_V1, KinectIntrinsics
from nanoflie.core.messages import DepthFrame
from nanoflie.sim.sensors.kinect_noise import (
    KinectNoiseModel,
    apply_kinect_noise,
    cached_noise_model,
    from_uint16_mm,
    nguyen_axial_sigma_m,
    to_uint16_mm,
)
from nanoflie.sim.sensors.options import KinectNoiseOptions, KinectRigOptions

__all__ = [
    "KINECT_V1", "KinectIntrinsics", "KinectNoiseOptions", "KinectNoiseModel", "KinectMount",
    "KinectRig", "KinectRigOptions", "add_kinect", "apply_kinect_noise", "from_uint16_mm",
    "depth_tessellation", "kinect_camera_xml_attrs", "kinect_mount", "nguyen_axial_sigma_m",
    "to_uint16_mm", "T_KtoW_from_camera",
]

# --------------------------------------------------------------------------------------------
# Mounting and rendering
# --------------------------------------------------------------------------------------------

R_KtoCAM = np.diag([1.0, -1.0, -1.0])  # OpenCV K (y down, z forward) to MuJoCo camera axes

# MuJoCo camera xyaxes (camera x and y axes in the parent frame) of each mount.
_MOUNT_XYAXES = {
    "ceiling": ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),  # looks down -z_W; image right = +x_W
    "table": ((0.0, -1.0, 0.0), (0.0, 0.0, 1.0)),  # looks along +x_W; image right = -y_W
}
_MOUNT_DEFAULTS = {"ceiling": ((0.0, 0.0), 2.5), "table": ((-1.0, 0.0), 0.8)}


@dataclass(frozen=True, slots=True)
class KinectMount:
    """Where a Kinect hangs: the camera's position in W and its MuJoCo xyaxes."""

    pos_W: tuple[float, float, float]
    xyaxes: tuple[tuple[float, float, float], tuple[float, float, float]]

    @property
    def R_CamtoW(self) -> np.ndarray:
        x = np.asarray(self.xyaxes[0], float)
        y = np.asarray(self.xyaxes[1], float)
        x /= np.linalg.norm(x)
        y -= x * (x @ y)
        y /= np.linalg.norm(y)
        return np.column_stack([x, y, np.cross(x, y)])

    @property
    def T_KtoW(self) -> np.ndarray:
        """4x4 pose of the Kinect frame K in W: p_W = T_KtoW @ [p_K, 1]."""
        return T_KtoW_from_camera(self.R_CamtoW, np.asarray(self.pos_W, float))


def T_KtoW_from_camera(R_CamtoW: np.ndarray, p_CaminW: np.ndarray) -> np.ndarray:
    """T_KtoW from a MuJoCo camera's orientation (data.cam_xmat) and position (data.cam_xpos)."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(R_CamtoW, float).reshape(3, 3) @ R_KtoCAM
    T[:3, 3] = np.asarray(p_CaminW, float).reshape(3)
    return T


def kinect_mount(
    mount: Literal["ceiling", "table"],
    height: float | None = None,
    xy: tuple[float, float] | None = None,
) -> KinectMount:
    """The standard mounts: ceiling at (0, 0, 2.5) looking down, table at (-1, 0, 0.8) along +x."""
    if mount not in _MOUNT_XYAXES:
        raise ScenarioError(f"unknown Kinect mount {mount!r}; allowed: 'ceiling', 'table'",
                            key="kinect.mount")
    xy0, h0 = _MOUNT_DEFAULTS[mount]
    px, py = xy if xy is not None else xy0
    pz = h0 if height is None else float(height)
    return KinectMount(pos_W=(float(px), float(py), pz), xyaxes=_MOUNT_XYAXES[mount])


def kinect_camera_xml_attrs(intrinsics: KinectIntrinsics = KINECT_V1) -> dict[str, Any]:
    """MJCF camera attributes that reproduce the Kinect pinhole exactly (f and principal point).

    ``principalpixel`` is the principal point's offset from the image centre, with the sign
    MuJoCo uses: (W-1)/2 - cx and (H-1)/2 - cy (checked against rendered geometry in the tests).
    """
    k = intrinsics
    pixel_m = 6e-6  # any sensor pitch works: MuJoCo only uses focal/sensor ratios
    return {
        "resolution": [k.width, k.height],
        "sensorsize": [k.width * pixel_m, k.height * pixel_m],
        "focalpixel": [k.fx, k.fy],
        "principalpixel": [0.5 * (k.width - 1) - k.cx, 0.5 * (k.height - 1) - k.cy],
    }


def add_kinect(
    root: Any,
    mount: Literal["ceiling", "table"] = "ceiling",
    height: float | None = None,
    xy: tuple[float, float] | None = None,
    name: str = "kinect",
    intrinsics: KinectIntrinsics = KINECT_V1,
    housing: bool = True,
) -> KinectMount:
    """Add a Kinect body and camera ``name`` to a ``dm_control.mjcf.RootElement``.

    The camera is named ``name`` (the body ``name + '_body'``); the offscreen buffer grows to the
    Kinect resolution. The optional housing is a visual-only box behind the camera, which the
    vehicle camera can see. Returns the mount, whose ``T_KtoW`` the tracker needs.
    """
    m = kinect_mount(mount, height, xy)
    body = root.worldbody.add("body", name=f"{name}_body", pos=list(m.pos_W))
    body.add("camera", name=name, xyaxes=[*m.xyaxes[0], *m.xyaxes[1]],
             **kinect_camera_xml_attrs(intrinsics))
    if housing:
        # 28 x 6 x 4 cm bar behind the optical centre (camera +z is backwards)
        R = m.R_CamtoW
        body.add("geom", name=f"{name}_housing", type="box", size=[0.14, 0.03, 0.02],
                 pos=list(R @ np.array([0.0, 0.0, 0.03])), xyaxes=[*m.xyaxes[0], *m.xyaxes[1]],
                 contype=0, conaffinity=0, rgba=[0.1, 0.1, 0.1, 1.0], mass=0.0)
    glob = getattr(root.visual, "global")
    glob.offwidth = max(int(glob.offwidth or 0), intrinsics.width)
    glob.offheight = max(int(glob.offheight or 0), intrinsics.height)
    return m


def depth_tessellation(model: Any, intrinsics: KinectIntrinsics = KINECT_V1,
                       tolerance_px: float = 0.25) -> tuple[int, int, int]:
    """(numslices, numstacks, numquads) for a depth-only render at the Kinect's resolution:
    :func:`nanoflie.sim.sensors.offscreen.depth_tessellation` at f and the minimum range."""
    from nanoflie.sim.sensors.offscreen import depth_tessellation as tessellation

    return tessellation(model, max(intrinsics.fx, intrinsics.fy), intrinsics.min_range_m,
                        tolerance_px)




class KinectRig:
    """Renders a Kinect depth frame from a MuJoCo model with a Kinect camera.

    ``render(data)`` returns a :class:`~nanoflie.core.messages.DepthFrame` (float32 metres, NaN
    invalid), captured at ``data.time``. The camera must have been added with
    :func:`add_kinect` (or carry the same intrinsics): its vertical field of view is checked.
    """

    def __init__(
        self,
        model: Any,
        camera_name: str,
        opts: KinectRigOptions | KinectNoiseOptions | None = None,
        rng: np.random.Generator | None = None,
    ) -> None:
        import mujoco

        from nanoflie.sim.sensors.offscreen import OffscreenView  # loads the GL backend

        if isinstance(opts, KinectNoiseOptions):
            opts = KinectRigOptions(noise=opts)
        self.opts = opts or KinectRigOptions()
        if self.opts.add_noise and rng is None:
            raise ValueError("KinectRig needs a numpy Generator (rng=) when add_noise is true")
        self.rng = rng
        k = self.opts.noise.intrinsics
        self.intrinsics = k
        cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera_name)
        if cam_id < 0:
            raise ScenarioError(f"model has no camera named {camera_name!r}; add one with "
                                "nanoflie.sim.sensors.kinect.add_kinect", key="kinect.camera")
        fovy = float(model.cam_fovy[cam_id])
        if abs(fovy - k.fovy_deg) > 0.05:
            raise ScenarioError(f"camera {camera_name!r} has fovy {fovy:.3f} deg; the Kinect "
                                f"needs {k.fovy_deg:.3f} (fy {k.fy})", key="kinect.camera")
        if model.vis.global_.offwidth < k.width or model.vis.global_.offheight < k.height:
            raise ScenarioError(f"offscreen buffer {model.vis.global_.offwidth}x"
                                f"{model.vis.global_.offheight} is smaller than {k.width}x"
                                f"{k.height}; set <visual><global offwidth offheight>",
                                key="visual.global")
        self.cam_id = cam_id
        self.camera_name = camera_name
        # depth only: segmentation-style drawing (no lights, textures, shadows or skybox)
        flags = {mujoco.mjtRndFlag.mjRND_SEGMENT: True, mujoco.mjtRndFlag.mjRND_IDCOLOR: True,
                 mujoco.mjtRndFlag.mjRND_SHADOW: False, mujoco.mjtRndFlag.mjRND_REFLECTION: False,
                 mujoco.mjtRndFlag.mjRND_SKYBOX: False}
        self._view = OffscreenView(model, cam_id, k.width, k.height, depth=True, offsamples=0,
                                   tessellation=depth_tessellation(model, k), flags=flags)
        # a symmetric pyramid around the (slightly off-centre) principal point, for culling
        self._cull_frustum = (
            float(model.vis.map.znear * model.stat.extent),
            max(k.cx + 0.5, k.width - 0.5 - k.cx) / k.fx * 1.01,
            max(k.cy + 0.5, k.height - 0.5 - k.cy) / k.fy * 1.01,
        )
        self._seq = 0

    def T_KtoW(self, data: Any) -> np.ndarray:
        """Ground-truth pose of K in W from the simulation state."""
        return T_KtoW_from_camera(data.cam_xmat[self.cam_id].reshape(3, 3),
                                  data.cam_xpos[self.cam_id])

    def render_true(self, data: Any) -> np.ndarray:
        """Noise-free planar depth (m, float32, a new array); the far plane where nothing is hit.

        Geoms outside the view are culled first (the depth image does not change).
        """
        view = self._view
        view.update(data, cull=view.frustum_cull(data, self.cam_id, *self._cull_frustum))
        return cv2.flip(view.render(), 0)  # OpenGL rows are bottom-up

    def render(self, data: Any) -> DepthFrame:
        """A depth frame at ``data.time`` (float32 m, NaN invalid), noisy if add_noise."""
        if self.opts.add_noise:
            assert self.rng is not None
            view = self._view
            view.update(data, cull=view.frustum_cull(data, self.cam_id, *self._cull_frustum))
            a, b = view.depth_coefficients()
            raw = view.render(linear=False)
            z = cached_noise_model(self.opts.noise).apply_raw(raw, a, b, self.rng)
        else:
            z = self.render_true(data)
            k = self.intrinsics
            z = np.where((z >= k.min_range_m) & (z <= k.max_range_m), z, np.nan).astype(np.float32)
        t = float(data.time)
        frame = DepthFrame(t_capture=t, t_receive=t + self.opts.latency_s, depth_m=z, seq=self._seq)
        self._seq += 1
        return frame

    def close(self) -> None:
        self._view.close()
