"""Kinect v1 depth noise: a structured-light model of what the sensor reports.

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

Where sources disagree (docs/facts.md, "Kinect v1"): the default ``noise_model="nguyen"`` draws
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
sigma and final division are 8-bit lookups. :meth:`KinectNoiseModel.apply_raw` takes the raw
OpenGL depth buffer directly (the disparity is linear in it).
"""

from __future__ import annotations

import math
import threading
from functools import lru_cache
from typing import Any

import cv2
import numpy as np

from nanoflie.core.errors import FrameError
from nanoflie.sim.sensors.options import KinectNoiseOptions

__all__ = [
    "KinectNoiseOptions", "KinectNoiseModel", "apply_kinect_noise", "from_uint16_mm",
    "nguyen_axial_sigma_m", "to_uint16_mm",
]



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
def cached_noise_model(opts: KinectNoiseOptions) -> KinectNoiseModel:
    """The shared :class:`KinectNoiseModel` of these options (built once, then cached)."""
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
    return cached_noise_model(opts or KinectNoiseOptions()).apply(depth_true_m, rng)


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
