"""The simulated analog PAL fisheye camera: MuJoCo render -> fisheye fields -> PAL chain.

The simulator calls :meth:`PalCamera.render_field` twice, ``field_dt`` (20 ms) apart in sim time,
then :meth:`PalCamera.compose`, which weaves the fields and adds the artefacts of the thesis
camera (docs/facts.md "PAL camera and lens"): sensor noise, the black border, motor interference
(without the 5 V regulator), transmission corruption, the capture lag and frame drops.

Rendering: each field renders an oversized pinhole view of the MJCF camera at half height
(:class:`~nanoflie.sim.sensors.offscreen.OffscreenView`), with the frustum set from the FOV model
(the MJCF camera's ``fovy`` is not used, only its pose), a near plane of ``znear_m`` so the
vehicle's own front motor mount stays in view (self-occlusion, thesis fig. 3.23), no shadows or
reflections, no skybox (``skybox``), and MSAA off (``msaa_samples``), since the remap
supersamples; see :mod:`nanoflie.sim.sensors.pal_remap`. With the black border on, the frustum
covers only the active part of the sensor. The raw bottom-up OpenGL rows go straight into the
remap (its maps are flipped once).

Culling (``cull``): the vehicle's parts that move rigidly with the camera and that
segmentation renders (four, shifted by +-1/4 px: twice the field resolution) show nowhere (rear
motors, the parts above the board) are never drawn, and every frame the geoms whose bounding
sphere lies outside the frustum are dropped. Neither changes the image. On Mesa's software
renderer each render pays for the vertices of every drawn geom (a few ms for a textured room
and a vehicle of 28-slice cylinders) plus the fill of its pixels (texturing is about a third);
the two renders are most of the camera's cost.

Frames: MuJoCo cameras look along -z with y up; the camera frame C of
:meth:`PalCamera.intrinsics` is x right, y down, z forward: p_C = (x_cam, -y_cam, -z_cam).
Images are uint8 grey (H, W), or RGB (H, W, 3) with ``colour``.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")

import cv2  # noqa: E402
import mujoco  # noqa: E402

from nanoflie.core.errors import ScenarioError  # noqa: E402
from nanoflie.core.geometry.camera_models import FovCamera, pal_fisheye_default  # noqa: E402
from nanoflie.core.geometry.camera_yaml import load_camera_yaml  # noqa: E402
from nanoflie.core.messages import CameraFrame  # noqa: E402
from nanoflie.sim.sensors.offscreen import OffscreenView, rigid_with  # noqa: E402
from nanoflie.sim.sensors.options import (
    PalCameraOptions,
)
from nanoflie.sim.sensors.pal_chain import (
    InterferenceReport,
    NoiseBank,
    apply_interference,
    border_mask,
    draw_capture_lag,
    weave,
)
from nanoflie.sim.sensors.pal_corruption import Corruption, apply_corruption, draw_corruption
from nanoflie.sim.sensors.pal_remap import FisheyeRemap


def clean_options(options: PalCameraOptions | None = None) -> PalCameraOptions:
    """``options`` with every artefact off and the border removed (for geometry checks)."""
    options = options or PalCameraOptions()
    return dataclasses.replace(options, artefacts=False,
                               border=dataclasses.replace(options.border, enabled=False))


@dataclass(frozen=True)
class PalFrameReport:
    """Ground truth about one composed frame, for tests and for scoring corrupt-frame detection."""

    seq: int
    dropped: bool
    lag_s: float
    corruption: Corruption = field(default_factory=Corruption)
    interference: InterferenceReport = field(default_factory=InterferenceReport)


class PalCamera:
    """The thesis' analog PAL fisheye camera on a MuJoCo camera."""

    def __init__(self, model: mujoco.MjModel, camera_name: str,
                 options: PalCameraOptions | None = None,
                 rng: np.random.Generator | None = None):
        self.options = options or PalCameraOptions()
        if rng is None:
            raise ValueError("PalCamera needs an explicit numpy.random.Generator (rng=...)")
        self._rng = rng
        self._cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera_name)
        if self._cam_id < 0:
            names = [model.camera(i).name for i in range(model.ncam)]
            raise ScenarioError(f"no camera '{camera_name}' in the model; allowed: {names}",
                                key="camera_name")
        self._camera = self._load_camera()
        artefacts = self.options.artefacts
        self._mask = border_mask((self._camera.height, self._camera.width), self.options.border)
        use_border = artefacts and self.options.border.enabled
        self.remap = FisheyeRemap(self._camera, self.options.remap,
                                  self._mask if use_border else None)
        self.view = self.remap.view
        self._scene_option = mujoco.MjvOption()
        self._scene_option.geomgroup[:] = 0
        for group in self.options.geom_groups:
            self._scene_option.geomgroup[group] = 1
        self._renderer = self._make_view(model, self.view.width, self.view.field_height)
        if self.options.cull and self.options.msaa_samples == 0:  # (MSAA would blend the ids)
            self._renderer.hidden = self._never_visible(model)
        if self.options.mipmap != "linear":
            self._renderer.set_mipmap_filter(nearest_level=True)
        self._grey = np.empty((self.view.field_height, self.view.width), np.uint8)
        shape: tuple[int, ...] = (self._camera.height, self._camera.width)
        if self.options.colour:
            shape += (3,)
        self._noise = (NoiseBank(shape, self.options.noise, rng)
                       if artefacts and self.options.noise.enabled else None)
        self.last_report: PalFrameReport | None = None

    def _load_camera(self) -> FovCamera:
        if not self.options.camera_file:
            return pal_fisheye_default()
        camera = load_camera_yaml(self.options.camera_file)
        if not isinstance(camera, FovCamera):
            raise ScenarioError("the PAL camera needs model: fov", file=self.options.camera_file,
                                key="model")
        return camera

    def _make_view(self, model: mujoco.MjModel, width: int, height: int) -> OffscreenView:
        flags = {mujoco.mjtRndFlag.mjRND_SHADOW: False,
                 mujoco.mjtRndFlag.mjRND_REFLECTION: False,
                 mujoco.mjtRndFlag.mjRND_SKYBOX: self.options.skybox}
        return OffscreenView(model, self._cam_id, width, height,
                             offsamples=self.options.msaa_samples,
                             scene_option=self._scene_option, flags=flags)

    @property
    def _frustum(self) -> tuple[float, float, float]:
        return self.options.znear_m, self.view.tan_half_x, self.view.tan_half_y

    def _never_visible(self, model: mujoco.MjModel) -> np.ndarray:
        """(ngeom,) bool: opaque geoms rigid with the camera that it never sees.

        Only those geoms are drawn (transparent ones hidden, as they hide nothing), as
        segmentations at the field resolution shifted by +-1/4 pixel in u and v (together a
        sampling at twice the resolution); other geoms can only occlude more.
        """
        rigid = rigid_with(model, int(model.cam_bodyid[self._cam_id]))
        mat = model.geom_matid
        alpha = np.where(mat >= 0, model.mat_rgba[np.maximum(mat, 0), 3], 1.0)
        opaque = (model.geom_rgba[:, 3] >= 1.0) & (alpha >= 1.0)
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        view = self._renderer
        flags = view.scene.flags.copy()
        view.scene.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = True
        view.scene.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = True
        view.scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = False
        near, tan_x, tan_y = self._frustum
        px_u, px_v = 2 * near * tan_x / view.width, 2 * near * tan_y / view.height
        seen = np.zeros(model.ngeom, bool)
        try:
            for du in (-0.25, 0.25):
                for dv in (-0.25, 0.25):
                    view.update(data, self._frustum, ~(rigid & opaque))
                    for cam in view.scene.camera:
                        cam.frustum_center += du * px_u
                        cam.frustum_top += dv * px_v
                        cam.frustum_bottom += dv * px_v
                    rgb = view.render().astype(np.int64)
                    ids = np.unique(rgb[..., 0] + (rgb[..., 1] << 8) + (rgb[..., 2] << 16))
                    segid_to_geom = {g.segid + 1: g.objid
                                     for g in view.scene.geoms[: view.scene.ngeom]
                                     if g.objtype == mujoco.mjtObj.mjOBJ_GEOM and g.segid >= 0}
                    for i in ids:
                        if int(i) in segid_to_geom:
                            seen[segid_to_geom[int(i)]] = True
        finally:
            view.scene.flags[:] = flags
        return rigid & opaque & ~seen

    def intrinsics(self) -> FovCamera:
        """The fisheye model of the frames (camera frame C: x right, y down, z forward)."""
        return self._camera

    def _render_raw(self, data: mujoco.MjData) -> np.ndarray:
        """The pinhole field render, bottom-up rows, in the renderer's own buffer."""
        view = self._renderer
        cull = None
        if self.options.cull:
            cull = view.frustum_cull(data, self._cam_id, *self._frustum)
        view.update(data, self._frustum, cull)
        return view.render()

    def render_pinhole(self, data: mujoco.MjData, height: int | None = None) -> np.ndarray:
        """The oversized pinhole view (RGB, row 0 at the top), ``height`` rows (one field's)."""
        height = height or self.view.field_height
        if height != self._renderer.height:
            raise ValueError(f"this renderer makes {self._renderer.height} rows, not {height}")
        return self._render_raw(data)[::-1].copy()

    def render_field(self, data: mujoco.MjData, parity: int) -> np.ndarray:
        """Render field ``parity`` (0: even rows, 1: odd rows) as (288, 720[, 3]) uint8."""
        raw = self._render_raw(data)
        if not self.options.colour:
            raw = cv2.cvtColor(raw, cv2.COLOR_RGB2GRAY, dst=self._grey)
        return self.remap.remap_field(raw, parity, bottom_up=True)

    def render_fields_at_once(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """(older, newer) fields from one render of ``data``: a frame without motion between
        its fields, at half the cost, for a consumer that rebuilds the older field anyway."""
        raw = self._render_raw(data)
        if not self.options.colour:
            raw = cv2.cvtColor(raw, cv2.COLOR_RGB2GRAY, dst=self._grey)
        older = self.options.older_parity
        return (self.remap.remap_field(raw, older, bottom_up=True),
                self.remap.remap_field(raw, 1 - older, bottom_up=True))

    def compose(self, older: np.ndarray, newer: np.ndarray, *, t_capture: float,
                thrust_frac: float, vbat_v: float, seq: int) -> CameraFrame | None:
        """Weave two fields and add the PAL artefacts; None if the frame is dropped.

        ``t_capture`` is the frame's timestamp as the simulator defines it (it passes the newer
        field's time, which the deinterlaced image keeps); t_receive = t_capture + lag.
        The ground truth is in :attr:`last_report`.
        """
        opts = self.options
        rng = self._rng
        lag = draw_capture_lag(opts.lag_mean_s, opts.lag_std_s, opts.lag_min_s, rng)
        if opts.artefacts and opts.drop_prob > 0 and rng.random() < opts.drop_prob:
            self.last_report = PalFrameReport(seq=seq, dropped=True, lag_s=lag)
            return None
        frame = weave(older, newer, opts.older_field)
        corruption = Corruption()
        interference = InterferenceReport()
        if opts.artefacts:
            if opts.border.enabled and opts.border.black_dn:
                frame[~self._mask] = opts.border.black_dn
            if self._noise is not None:
                noisy = frame.astype(np.int16)
                noisy += self._noise.sample(rng)
                frame = np.clip(noisy, 0, 255).astype(np.uint8)
            frame, interference = apply_interference(frame, thrust_frac, opts.interference, rng)
            corruption = draw_corruption(frame.shape[0], opts.corruption, vbat_v, rng)
            frame = apply_corruption(frame, corruption)
        self.last_report = PalFrameReport(seq=seq, dropped=False, lag_s=lag,
                                          corruption=corruption, interference=interference)
        return CameraFrame(t_capture=t_capture, t_receive=t_capture + lag, image=frame,
                           interlaced=True, seq=seq, corrupt=corruption.corrupt)

    def close(self) -> None:
        self._renderer.close()

    def __enter__(self) -> PalCamera:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def camera_point_C(model: mujoco.MjModel, data: mujoco.MjData, camera_name: str,
                   p_W: np.ndarray) -> np.ndarray:
    """World points (N, 3) -> the camera frame C (x right, y down, z forward) of a MuJoCo camera."""
    cam = model.camera(camera_name).id
    R_CamtoW = data.cam_xmat[cam].reshape(3, 3)  # columns: camera x, y, z in world
    p_inCam = (np.asarray(p_W, float) - data.cam_xpos[cam]) @ R_CamtoW
    return p_inCam * np.array([1.0, -1.0, -1.0])
