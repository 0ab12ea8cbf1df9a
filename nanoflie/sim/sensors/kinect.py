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

Speed (budget: 10 ms a depth frame, render and noise, on a 2-core CPU): the noise model works in
preallocated float32 buffers with one OpenCV pass per step and uint8 masks; its Gaussian draws
are windows of a pre-drawn table chosen by the Generator (:class:`_GaussianBank`), and the
sigma and final division are 8-bit lookups. :class:`KinectRig` renders depth only (no lights or
textures), culls the geoms outside the view, uses coarser built-in meshes where the depth image
cannot tell (:func:`depth_tessellation`), and feeds the raw depth buffer straight to the noise
model (the disparity is linear in it).

Frames: the Kinect frame K follows OpenCV (x right, y down, z forward). A MuJoCo camera looks
along its -z axis with y up, so ``R_KtoCam = diag(1, -1, -1)`` and
``R_KtoW = R_CamtoW @ diag(1, -1, -1)``. ``T_KtoW`` is a 4x4 homogeneous transform with
``p_W = T_KtoW @ [p_K, 1]`` (the pose of K in W). MuJoCo's depth buffer, linearised by
``mujoco.Renderer``, is the planar depth along the optical axis (z in K), the quantity a
Kinect reports; the rendering test checks this on a floor plane.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any, Literal

import cv2
import numpy as np

from nanoflie.config import bounded
from nanoflie.errors import FrameError, ScenarioError
from nanoflie.geometry.kinect_intrinsics import KINECT_V1, KinectIntrinsics
from nanoflie.messages import DepthFrame

__all__ = [
    "KINECT_V1", "KinectIntrinsics", "KinectNoiseOptions", "KinectNoiseModel", "KinectMount",
    "KinectRig", "KinectRigOptions", "add_kinect", "apply_kinect_noise", "from_uint16_mm",
    "depth_tessellation", "kinect_camera_xml_attrs", "kinect_mount", "nguyen_axial_sigma_m",
    "to_uint16_mm", "T_KtoW_from_camera",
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


_ROUND_MAGIC = 12582912.0  # 1.5 * 2^23: x + it - it rounds a float32 x to an integer


class _GaussianBank:
    """Standard-normal float32 frames, pre-drawn once; each draw is a random window and sign.

    ``standard_normal`` for three 640x480 fields a frame takes about 4 ms of the 10 ms. The
    bank is a fixed table (its own seed, like a lookup table); every per-frame choice (frame,
    32 x 32 window offset, sign) comes from the Generator passed in, so a seed gives the same
    frames. Per-pixel statistics are exact and pixels stay independent within a draw; two draws
    repeat the same pattern with probability 1 / (2 * frames * 1024).
    """

    PAD = 32
    _SEED = 0x4B696E65  # a fixed table, not a stream: per-frame draws use the caller's rng

    def __init__(self, shape: tuple[int, int], frames: int = 4) -> None:
        self.shape = shape
        table_rng = np.random.default_rng(self._SEED)
        self._frames = table_rng.standard_normal(
            (frames, shape[0] + self.PAD, shape[1] + self.PAD), dtype=np.float32)

    def draw(self, rng: np.random.Generator) -> tuple[np.ndarray, float]:
        """(window view (H, W), sign +-1.0)."""
        k, dy, dx, sign = rng.integers([0, 0, 0, 0], [len(self._frames), self.PAD, self.PAD, 2])
        h, w = self.shape
        return self._frames[k, dy:dy + h, dx:dx + w], (1.0 if sign else -1.0)


@lru_cache(maxsize=4)
def _gaussian_bank(shape: tuple[int, int]) -> _GaussianBank:
    return _GaussianBank(shape)


class KinectNoiseModel:
    """Precomputed grids, tables and kernels for one set of options; :meth:`apply` is the hot
    path. Masks are uint8 0/255 and every full-frame step is one OpenCV pass in float32."""

    def __init__(self, opts: KinectNoiseOptions) -> None:
        self.opts = opts
        k = opts.intrinsics
        self._shape = (k.height, k.width)
        u = np.arange(k.width, dtype=np.float32)
        v = np.arange(k.height, dtype=np.float32)
        self._map_u, self._map_v = np.meshgrid(u, v)
        self._map_v_flipped = np.ascontiguousarray(self._map_v[::-1])
        self._fb = np.float32(k.fb_px_m)
        self._window = cv2.getStructuringElement(cv2.MORPH_RECT, (opts.window_px, opts.window_px))
        # The widest possible shadow, in range: f b (1/z_min - 1/z_max), plus margin.
        self._shadow_len = int(math.ceil(k.fb_px_m * abs(opts.projector_x_m) / k.baseline_m
                                         * (1.0 / k.min_range_m - 1.0 / k.max_range_m))) + 2
        self._shadow_kernel = np.ones((1, self._shadow_len), np.uint8)
        self._disp_min = float(k.fb_px_m / k.max_range_m)
        self._disp_max = float(k.fb_px_m / k.min_range_m)
        # sigma_d(d) as a 256-entry table indexed by round(d * _lut_scale) (cv2.LUT, 8-bit): the
        # in-range disparities span the table at about 0.2 px a step, where sigma_d changes by
        # under 0.5 %; larger disparities (closer than the range) saturate at the last entry.
        self._lut_scale = min(8.0, 254.0 / self._disp_max)
        d_lut = np.arange(256, dtype=np.float32) / np.float32(self._lut_scale)
        self._sigma_lut = self._disparity_sigma_exact(d_lut).astype(np.float32)
        # final step: z = fb q / round(d q) where valid, NaN elsewhere (mask 0 -> NaN, 255 -> fb q)
        q = float(opts.subpixel_steps)
        self._numerator_lut = np.full(256, np.nan, np.float32)
        self._numerator_lut[255] = self._fb * np.float32(q)
        self._bank = _gaussian_bank(self._shape)
        self._f = np.empty((4,) + self._shape, np.float32)
        self._m = np.empty((3,) + self._shape, np.uint8)
        self._lock = threading.Lock()

    def _checked(self, depth_true_m: np.ndarray) -> np.ndarray:
        z = np.asarray(depth_true_m, dtype=np.float32)
        if z.shape != self._shape:
            raise FrameError(
                f"Kinect depth must be {self._shape[0]}x{self._shape[1]} (H x W), got {z.shape}; "
                "render at the Kinect resolution or pass matching KinectIntrinsics"
            )
        return z

    def _disparity_into(self, z: np.ndarray, out: np.ndarray, ok: np.ndarray) -> np.ndarray:
        with np.errstate(divide="ignore", invalid="ignore"):
            np.divide(self._fb, z, out=out)
        # finite and positive (NaN, inf, 0 and negative depths fail); OpenCV's inRange is NaN-safe
        cv2.inRange(out, 1e-30, 3e38, dst=ok)
        np.copyto(out, 0.0, where=ok == 0)
        return out

    def disparity(self, depth_true_m: np.ndarray) -> np.ndarray:
        """True disparity in px (f b / z); 0 where the input depth is invalid (NaN, inf, <= 0)."""
        z = self._checked(depth_true_m)
        return self._disparity_into(z, np.empty(self._shape, np.float32),
                                    np.empty(self._shape, np.uint8))

    def apply(self, depth_true_m: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The measured depth (float32 m, NaN invalid), a new array; see the module docstring."""
        z = self._checked(depth_true_m)
        with self._lock:  # the work buffers are shared by every user of these options
            return self._apply(z, rng)

    def apply_raw(self, w: np.ndarray, a: float, b: float,
                  rng: np.random.Generator) -> np.ndarray:
        """:meth:`apply` on a raw bottom-up OpenGL depth buffer ``w`` with z = b / (w + a).

        The disparity f b / z = (f b / b) w + f b a / b is linear in ``w``, so this skips the
        linearisation, the division and the row flip (folded into the shift maps).
        """
        w = self._checked(w)
        with self._lock:
            scale = float(self._fb) / float(b)
            d = cv2.addWeighted(w, scale, w, 0.0, scale * float(a), dst=self._f[0])
            return self._from_disparity(d, rng, bottom_up=True)

    def _apply(self, z: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return self._from_disparity(self._disparity_into(z, self._f[0], self._m[0]), rng)

    def _from_disparity(self, d: np.ndarray, rng: np.random.Generator,
                        bottom_up: bool = False) -> np.ndarray:
        o = self.opts
        f, m = self._f, self._m  # float32 and uint8 (0/255) work buffers; d is f[0]
        if o.shift_sigma_px > 0.0:
            nu, su = self._bank.draw(rng)
            nv, sv = self._bank.draw(rng)
            cv2.scaleAdd(nu, su * o.shift_sigma_px, self._map_u, dst=f[1])
            if bottom_up:  # top-down row v + shift is bottom-up row (H - 1 - v) - shift
                cv2.scaleAdd(nv, -sv * o.shift_sigma_px, self._map_v_flipped, dst=f[2])
            else:
                cv2.scaleAdd(nv, sv * o.shift_sigma_px, self._map_v, dst=f[2])
            d = cv2.remap(d, f[1], f[2], cv2.INTER_LINEAR, dst=f[3],
                          borderMode=cv2.BORDER_REPLICATE)
        elif bottom_up:
            d = cv2.flip(d, 0, dst=f[3])
        valid = cv2.inRange(d, self._disp_min, self._disp_max, dst=m[1])
        if o.window_px > 1:
            cv2.dilate(d, self._window, dst=f[1])
            cv2.erode(d, self._window, dst=f[2])
            cv2.subtract(f[1], f[2], dst=f[1])
            cv2.compare(f[1], float(o.window_tolerance_px), cv2.CMP_LE, dst=m[0])
            cv2.bitwise_and(valid, cv2.dilate(m[0], self._window, dst=m[2]), dst=valid)
        if o.projector_shadows and o.projector_x_m != 0.0:
            cv2.bitwise_and(valid, self._lit_mask(d, f[1], f[2], m[0]), dst=valid)
        if o.mocap_ir_interference:
            cv2.bitwise_and(valid, cv2.bitwise_not(self._ir_blobs(rng)), dst=valid)
        if o.noise_model != "none":
            noise, sign = self._bank.draw(rng)
            if o.noise_model == "constant":
                d = cv2.scaleAdd(noise, sign * o.disparity_sigma_px, d, dst=f[2])
            else:
                index = cv2.convertScaleAbs(d, alpha=self._lut_scale, dst=m[0])
                sigma_d = cv2.LUT(index, self._sigma_lut, dst=f[1])
                cv2.multiply(sigma_d, noise, dst=f[1], scale=sign)
                d = cv2.add(d, f[1], dst=f[2])
        # round(d q) by the float32 magic number 1.5 * 2^23 (exact for |d q| < 2^22; larger
        # disparities are out of range and already invalid): two passes instead of np.rint's one
        # slow one
        dq = cv2.addWeighted(d, float(o.subpixel_steps), d, 0.0, _ROUND_MAGIC, dst=f[1])
        cv2.subtract(dq, _ROUND_MAGIC, dst=dq)
        cv2.bitwise_and(valid, cv2.compare(dq, 0.0, cv2.CMP_GT, dst=m[0]), dst=valid)
        out = cv2.LUT(valid, self._numerator_lut)  # fb q where valid, NaN elsewhere
        return cv2.divide(out, dq, dst=out)

    def _disparity_sigma_exact(self, d: np.ndarray) -> np.ndarray:
        o = self.opts
        # Total axial variance = Gaussian part + quantisation (step^2 / 12): draw the Gaussian
        # part so that the total follows Nguyen's sigma_z(z).
        with np.errstate(divide="ignore"):
            z = self._fb / np.maximum(d, np.float32(self._disp_min))
        dz0 = z - np.float32(o.nguyen_z0_m)
        sz = np.float32(o.nguyen_a_m) + np.float32(o.nguyen_b_m) * dz0 * dz0
        step = z * z / (np.float32(o.subpixel_steps) * self._fb)
        var = np.maximum(sz * sz - step * step / np.float32(12.0), 0.0)
        return np.sqrt(var) * d * d / self._fb  # dd = dz f b / z^2 = dz d^2 / (f b)

    def _lit_mask(self, d: np.ndarray, up: np.ndarray | None = None,
                  m: np.ndarray | None = None, lit: np.ndarray | None = None) -> np.ndarray:
        """uint8 255 where the projector lights the pixel: a z-buffer test in projector columns.

        Projector column of pixel u: u_p = u - d s, s = projector_x / baseline. With the projector
        to the right (s > 0) pixel u is in shadow when some pixel to its right maps to a smaller
        projector column (a nearer surface overlapping it from the projector's view).
        """
        o = self.opts
        s = float(o.projector_x_m / o.intrinsics.baseline_m)
        up = cv2.scaleAdd(d, -s, self._map_u, dst=up)
        tol = float(o.shadow_tolerance_px)
        n = self._shadow_len
        if s > 0:
            # running min over [u, u + n) (anchor at the left end of the kernel)
            m = cv2.erode(up, self._shadow_kernel, dst=m, anchor=(0, 0),
                          borderType=cv2.BORDER_REPLICATE)
            return cv2.compare(cv2.subtract(up, m, dst=m), tol, cv2.CMP_LE, dst=lit)
        m = cv2.dilate(up, self._shadow_kernel, dst=m, anchor=(n - 1, 0),
                       borderType=cv2.BORDER_REPLICATE)
        return cv2.compare(cv2.subtract(m, up, dst=m), tol, cv2.CMP_LE, dst=lit)

    def _ir_blobs(self, rng: np.random.Generator) -> np.ndarray:
        """uint8 255 inside the random blobs of mocap IR strobes."""
        o = self.opts
        mask = np.zeros(self._shape, np.uint8)
        count = int(rng.poisson(o.ir_blobs_per_frame))
        if count:
            h, w = self._shape
            us = rng.integers(0, w, count)
            vs = rng.integers(0, h, count)
            rs = rng.uniform(o.ir_blob_radius_px[0], o.ir_blob_radius_px[1], count)
            for u, v, r in zip(us, vs, rs, strict=True):
                cv2.circle(mask, (int(u), int(v)), int(round(r)), 255, thickness=-1)
        return mask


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


def depth_tessellation(model: Any, intrinsics: KinectIntrinsics = KINECT_V1,
                       tolerance_px: float = 0.25) -> tuple[int, int, int]:
    """(numslices, numstacks, numquads) for a depth-only render at the Kinect's resolution:
    :func:`nanoflie.sim.sensors.offscreen.depth_tessellation` at f and the minimum range."""
    from nanoflie.sim.sensors.offscreen import depth_tessellation as tessellation

    return tessellation(model, max(intrinsics.fx, intrinsics.fy), intrinsics.min_range_m,
                        tolerance_px)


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
            z = _model_for(self.opts.noise).apply_raw(view.render(linear=False), a, b, self.rng)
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
