"""Kinect v1 depth sensor: intrinsics, a structured-light noise model and a MuJoCo rig.

The noise model (:func:`apply_kinect_noise`) turns a true metric depth image into what a
Kinect v1 would report, in this order:

1. **Random shift** (ICL-NUIM / SimKinect recipe): every pixel samples the true disparity at a
   position jittered by N(0, ``shift_sigma_px``) in u and v (bilinear). Edges become ragged and
   mixed ("flying") values appear at depth discontinuities.
2. **Disparity**: d = f b / z with the 7.5 cm projector baseline; invalid input reads d = 0.
3. **9x9 correlation-window validity**: a pixel is kept only when some 9x9 window that contains
   it spans a single smooth surface (disparity range within ``window_tolerance_px``). This is a
   morphological opening of the locally consistent region: structures thinner than the window
   and flying pixels drop out, large surfaces keep their edges.
4. **Projector shadows**: background pixels that the projector cannot light, because a nearer
   surface sits between them and the projector, are invalid. The hole beside a depth edge is
   f b (1/z_front - 1/z_back) px wide. The projector sits at ``projector_x_m`` along the x axis
   of the IR camera frame K (x right, y down, z forward). With the default +7.5 cm (Kinect v1:
   the projector is to the right of the IR camera, seen from behind the sensor) the holes lie to
   the *left* (-u) of foreground objects, the side facing away from the projector, as in real
   Kinect v1 images.
5. **Axial noise** added in disparity space, then **1/8 px quantisation**, so the depth step is
   z^2 / (8 f b) (2.9 mm at 1 m, 11.5 mm at 2 m).
6. **Range**: true depth outside 0.8 .. 4.0 m is invalid.

Where sources disagree (FACTS.md, sensor models): the default ``noise_model="nguyen"`` draws
disparity noise so that the *total* axial standard deviation, Gaussian noise and quantisation
together, follows Nguyen et al. (2012): sigma_z = 0.0012 + 0.0019 (z - 0.4)^2 m. The
ICL-NUIM / SimKinect constant disparity noise of sigma 1/6 px is ``noise_model="constant"``
(about 2.5x noisier at 2 m). Optional mocap-IR interference adds random invalid blobs, as the
thesis saw under the Qualisys IR strobes (sec. 7.2).

Output: float32 metres with NaN where invalid (REP 118); :func:`to_uint16_mm` gives the ROS
``16UC1`` encoding with 0 where invalid.

Frames: the Kinect frame K follows OpenCV (x right, y down, z forward). A MuJoCo camera looks
along its -z axis with y up, so ``R_KtoCam = diag(1, -1, -1)`` and
``R_KtoW = R_CamtoW @ diag(1, -1, -1)``. ``T_KtoW`` is a 4x4 homogeneous transform with
``p_W = T_KtoW @ [p_K, 1]`` (the pose of K in W). MuJoCo's depth buffer, linearised by
``mujoco.Renderer``, is the planar depth along the optical axis (z in K), the quantity a
Kinect reports; the rendering test checks this on a floor plane.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any, Literal

import cv2
import numpy as np
from nanoflie.estimation.kinect.intrinsics import KINECT_V1, KinectIntrinsics
from scipy.special import ndtri

from nanoflie.config import bounded
from nanoflie.errors import FrameError, ScenarioError
from nanoflie.messages import DepthFrame

__all__ = [
    "KINECT_V1", "KinectIntrinsics", "KinectNoiseOptions", "KinectNoiseModel", "KinectMount",
    "KinectRig", "KinectRigOptions", "add_kinect", "apply_kinect_noise", "from_uint16_mm",
    "kinect_camera_xml_attrs", "kinect_mount", "nguyen_axial_sigma_m", "to_uint16_mm",
    "T_KtoW_from_camera",
]

# --------------------------------------------------------------------------------------------
# Intrinsics
# --------------------------------------------------------------------------------------------



# --------------------------------------------------------------------------------------------
# Noise model
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class KinectNoiseOptions:
    """Options of :func:`apply_kinect_noise`; defaults follow FACTS.md (Kinect v1 depth)."""

    intrinsics: KinectIntrinsics = field(default_factory=KinectIntrinsics)
    noise_model: Literal["nguyen", "constant", "none"] = "nguyen"
    nguyen_a_m: float = bounded(0.0012, 0.0, 0.1, "axial sigma = a + b (z - z0)^2 (Nguyen 2012)")
    nguyen_b_m: float = bounded(0.0019, 0.0, 0.1)
    nguyen_z0_m: float = bounded(0.4, 0.0, 2.0)
    disparity_sigma_px: float = bounded(1.0 / 6.0, 0.0, 2.0, "noise_model='constant' (SimKinect)")
    subpixel_steps: int = bounded(8, 1, 64, "disparity quantised in 1/subpixel_steps px")
    shift_sigma_px: float = bounded(0.5, 0.0, 3.0, "random pixel shift (ICL-NUIM / SimKinect)")
    window_px: int = bounded(9, 1, 31, "correlation window; thinner structures drop out")
    window_tolerance_px: float = bounded(1.0, 0.0, 20.0, "disparity range of one smooth surface")
    projector_shadows: bool = True
    projector_x_m: float = bounded(0.075, -0.2, 0.2, "projector position on the K x axis")
    shadow_tolerance_px: float = bounded(0.1, 0.0, 5.0)
    mocap_ir_interference: bool = False
    ir_blobs_per_frame: float = bounded(6.0, 0.0, 200.0, "mean of a Poisson count")
    ir_blob_radius_px: tuple[float, float] = (3.0, 25.0)

    def __post_init__(self) -> None:
        if self.window_px % 2 != 1:
            raise ScenarioError(
                f"window_px must be odd, got {self.window_px}", key="kinect.noise.window_px"
            )
        lo, hi = self.ir_blob_radius_px
        if not 0.0 < lo <= hi:
            raise ScenarioError(
                f"ir_blob_radius_px must be 0 < min <= max, got {self.ir_blob_radius_px}",
                key="kinect.noise.ir_blob_radius_px",
            )


def nguyen_axial_sigma_m(z: Any, opts: KinectNoiseOptions | None = None) -> np.ndarray:
    """Axial noise std (m) of the Kinect v1 at depth z (Nguyen et al. 2012)."""
    o = opts or KinectNoiseOptions()
    z_ = np.asarray(z, dtype=np.float64)
    return o.nguyen_a_m + o.nguyen_b_m * (z_ - o.nguyen_z0_m) ** 2


@lru_cache(maxsize=1)
def _normal_lut8() -> np.ndarray:
    """Inverse normal CDF at the 256 mid-quantiles, rescaled to unit variance.

    Random bytes from the Generator looked up in this table (``cv2.LUT``) cost a tenth of
    ``standard_normal``, which alone would take a third of the frame budget, and keep every
    draw on the Generator passed in. The sum of two lookups over sqrt(2) reaches 4 sigma.
    """
    lut = ndtri((np.arange(256) + 0.5) / 256.0)
    return (lut / lut.std()).astype(np.float32)


def _normal8(rng: np.random.Generator, shape: tuple[int, int]) -> np.ndarray:
    """Approximately standard-normal float32 field (256 levels, tails to 2.9 sigma)."""
    raw = np.frombuffer(rng.bytes(shape[0] * shape[1]), np.uint8).reshape(shape)
    return cv2.LUT(raw, _normal_lut8())


def _normal16(rng: np.random.Generator, shape: tuple[int, int]) -> np.ndarray:
    """Standard-normal float32 field from two 8-bit lookups (65536 levels, tails to 4 sigma)."""
    a = _normal8(rng, shape)
    a += _normal8(rng, shape)
    a *= np.float32(1.0 / math.sqrt(2.0))
    return a


_LUT_PER_PX = 16.0


class KinectNoiseModel:
    """Precomputed grids and kernels for one set of options; :meth:`apply` is the hot path."""

    def __init__(self, opts: KinectNoiseOptions) -> None:
        self.opts = opts
        k = opts.intrinsics
        self._shape = (k.height, k.width)
        u = np.arange(k.width, dtype=np.float32)
        v = np.arange(k.height, dtype=np.float32)
        self._map_u, self._map_v = np.meshgrid(u, v)
        self._fb = np.float32(k.fb_px_m)
        self._window = cv2.getStructuringElement(cv2.MORPH_RECT, (opts.window_px, opts.window_px))
        # The widest possible shadow, in range: f b (1/z_min - 1/z_max), plus margin.
        self._shadow_len = int(math.ceil(k.fb_px_m * abs(opts.projector_x_m) / k.baseline_m
                                         * (1.0 / k.min_range_m - 1.0 / k.max_range_m))) + 2
        self._shadow_kernel = np.ones((1, self._shadow_len), np.uint8)
        self._disp_min = np.float32(k.fb_px_m / k.max_range_m)
        self._disp_max = np.float32(k.fb_px_m / k.min_range_m)
        # sigma_d as a function of d, sampled every 1/_LUT_PER_PX px and read back with
        # cv2.remap (linear interpolation): 3x faster than evaluating the model per pixel.
        d_lut = np.arange(int(self._disp_max * _LUT_PER_PX) + 2, dtype=np.float32) / _LUT_PER_PX
        self._sigma_lut = self._disparity_sigma_exact(d_lut).astype(np.float32).reshape(1, -1)
        self._zeros = np.zeros(self._shape, np.float32)

    def disparity(self, depth_true_m: np.ndarray) -> np.ndarray:
        """True disparity in px (f b / z); 0 where the input depth is invalid (NaN, inf, <= 0)."""
        z = np.asarray(depth_true_m, dtype=np.float32)
        if z.shape != self._shape:
            raise FrameError(
                f"Kinect depth must be {self._shape[0]}x{self._shape[1]} (H x W), got {z.shape}; "
                "render at the Kinect resolution or pass matching KinectIntrinsics"
            )
        with np.errstate(divide="ignore", invalid="ignore"):
            d = self._fb / z
        d[~(d > 0.0)] = 0.0  # NaN, -inf (z < 0) and 0 (z = inf)
        d[np.isinf(d)] = 0.0  # z == 0
        return d

    def apply(self, depth_true_m: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        o = self.opts
        d = self.disparity(depth_true_m)
        if o.shift_sigma_px > 0.0:
            su = _normal8(rng, self._shape)
            sv = _normal8(rng, self._shape)
            su *= np.float32(o.shift_sigma_px)
            sv *= np.float32(o.shift_sigma_px)
            su += self._map_u
            sv += self._map_v
            d = cv2.remap(d, su, sv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        valid = (d >= self._disp_min) & (d <= self._disp_max)
        if o.window_px > 1:
            spread = cv2.dilate(d, self._window) - cv2.erode(d, self._window)
            consistent = (spread <= np.float32(o.window_tolerance_px)).view(np.uint8)
            valid &= cv2.dilate(consistent, self._window).view(bool)
        if o.projector_shadows and o.projector_x_m != 0.0:
            valid &= ~self._shadow_mask(d)
        if o.mocap_ir_interference:
            valid &= ~self._ir_blobs(rng)
        sigma_d = self._disparity_sigma(d)
        if sigma_d is not None:
            d = d + sigma_d * _normal16(rng, self._shape)
        q = np.float32(o.subpixel_steps)
        d = np.rint(d * q) / q
        valid &= d > 0.0
        with np.errstate(divide="ignore"):
            z = self._fb / d
        z[~valid] = np.nan
        return z

    def _disparity_sigma(self, d: np.ndarray) -> np.ndarray | float | None:
        o = self.opts
        if o.noise_model == "none":
            return None
        if o.noise_model == "constant":
            return np.float32(o.disparity_sigma_px)
        return cv2.remap(self._sigma_lut, d * np.float32(_LUT_PER_PX), self._zeros,
                         cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)

    def _disparity_sigma_exact(self, d: np.ndarray) -> np.ndarray:
        o = self.opts
        # Total axial variance = Gaussian part + quantisation (step^2 / 12): draw the Gaussian
        # part so that the total follows Nguyen's sigma_z(z).
        with np.errstate(divide="ignore"):
            z = self._fb / np.maximum(d, self._disp_min)
        dz0 = z - np.float32(o.nguyen_z0_m)
        sz = np.float32(o.nguyen_a_m) + np.float32(o.nguyen_b_m) * dz0 * dz0
        step = z * z / (np.float32(o.subpixel_steps) * self._fb)
        var = np.maximum(sz * sz - step * step / np.float32(12.0), 0.0)
        return np.sqrt(var) * d * d / self._fb  # dd = dz f b / z^2 = dz d^2 / (f b)

    def _shadow_mask(self, d: np.ndarray) -> np.ndarray:
        """Pixels the projector cannot light: a z-buffer test in projector columns per row.

        Projector column of pixel u: u_p = u - d s, s = projector_x / baseline. With the projector
        to the right (s > 0) pixel u is hidden when some pixel to its right maps to a smaller
        projector column (a nearer surface overlapping it from the projector's view).
        """
        o = self.opts
        s = np.float32(o.projector_x_m / o.intrinsics.baseline_m)
        up = self._map_u - d * s
        tol = np.float32(o.shadow_tolerance_px)
        n = self._shadow_len
        if s > 0:
            # running min over [u, u + n) (anchor at the left end of the kernel)
            m = cv2.erode(up, self._shadow_kernel, anchor=(0, 0), borderType=cv2.BORDER_REPLICATE)
            return up > m + tol
        m = cv2.dilate(up, self._shadow_kernel, anchor=(n - 1, 0), borderType=cv2.BORDER_REPLICATE)
        return up < m - tol

    def _ir_blobs(self, rng: np.random.Generator) -> np.ndarray:
        o = self.opts
        mask = np.zeros(self._shape, np.uint8)
        count = int(rng.poisson(o.ir_blobs_per_frame))
        if count:
            h, w = self._shape
            us = rng.integers(0, w, count)
            vs = rng.integers(0, h, count)
            rs = rng.uniform(o.ir_blob_radius_px[0], o.ir_blob_radius_px[1], count)
            for u, v, r in zip(us, vs, rs, strict=True):
                cv2.circle(mask, (int(u), int(v)), int(round(r)), 1, thickness=-1)
        return mask.view(bool)


@lru_cache(maxsize=8)
def _model_for(opts: KinectNoiseOptions) -> KinectNoiseModel:
    return KinectNoiseModel(opts)


def apply_kinect_noise(
    depth_true_m: np.ndarray,
    rng: np.random.Generator,
    opts: KinectNoiseOptions | None = None,
) -> np.ndarray:
    """Kinect v1 measurement of a true planar depth image (H, W) in metres.

    Returns float32 metres with NaN where the sensor reports no depth. See the module docstring
    for the stages; precomputed state is cached per options.
    """
    return _model_for(opts or KinectNoiseOptions()).apply(depth_true_m, rng)


def to_uint16_mm(depth_m: np.ndarray) -> np.ndarray:
    """float32 metres (NaN/inf/<=0 invalid) to uint16 millimetres with 0 invalid (REP 118)."""
    z = np.asarray(depth_m, dtype=np.float64)
    ok = np.isfinite(z) & (z > 0.0) & (z < 65.5355)
    out = np.zeros(z.shape, np.uint16)
    out[ok] = np.rint(z[ok] * 1000.0).astype(np.uint16)
    return out


def from_uint16_mm(depth_mm: np.ndarray) -> np.ndarray:
    """uint16 millimetres (0 invalid) to float32 metres with NaN invalid (REP 118)."""
    mm = np.asarray(depth_mm)
    if mm.dtype != np.uint16:
        raise FrameError(f"expected a uint16 depth image in mm, got dtype {mm.dtype}")
    z = mm.astype(np.float32) / np.float32(1000.0)
    z[mm == 0] = np.nan
    return z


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


@dataclass(frozen=True)
class KinectRigOptions:
    """A rendered Kinect: noise, transport latency and whether to add noise at all."""

    noise: KinectNoiseOptions = field(default_factory=KinectNoiseOptions)
    latency_s: float = bounded(0.02, 0.0, 1.0, "capture to receive (thesis Table 7.5: ~20 ms)")
    add_noise: bool = True


class KinectRig:
    """Renders a Kinect depth frame from a MuJoCo model with a Kinect camera.

    ``render(data)`` returns a :class:`~nanoflie.messages.DepthFrame` (float32 metres, NaN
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
        self._renderer = mujoco.Renderer(model, k.height, k.width)
        self._renderer.enable_depth_rendering()
        self._seq = 0

    def T_KtoW(self, data: Any) -> np.ndarray:
        """Ground-truth pose of K in W from the simulation state."""
        return T_KtoW_from_camera(data.cam_xmat[self.cam_id].reshape(3, 3),
                                  data.cam_xpos[self.cam_id])

    def render_true(self, data: Any) -> np.ndarray:
        """Noise-free planar depth (m), NaN where nothing is in range of the far plane."""
        self._renderer.update_scene(data, camera=self.cam_id)
        z = np.asarray(self._renderer.render(), dtype=np.float32)
        return z

    def render(self, data: Any) -> DepthFrame:
        z = self.render_true(data)
        if self.opts.add_noise:
            assert self.rng is not None
            z = apply_kinect_noise(z, self.rng, self.opts.noise)
        else:
            k = self.intrinsics
            z = np.where((z >= k.min_range_m) & (z <= k.max_range_m), z, np.nan).astype(np.float32)
        t = float(data.time)
        frame = DepthFrame(t_capture=t, t_receive=t + self.opts.latency_s, depth_m=z, seq=self._seq)
        self._seq += 1
        return frame

    def close(self) -> None:
        self._renderer.close()
