"""Camera models shared by the simulator and the SLAM.

Camera frame C follows OpenCV: z along the optical axis, x right, y down. Pixel coordinates
follow OpenCV too: the centre of the top-left pixel is (0, 0), so an image spans
``[-0.5, width - 0.5) x [-0.5, height - 0.5)`` and its centre is ``((width-1)/2, (height-1)/2)``.

Three models:

* :class:`FovCamera`, the field-of-view model of Devernay and Faugeras (2001), as PTAM and
  COLMAP (``FOV``) implement it. With the normalised pinhole radius ``r_u = |(x/z, y/z)|``::

      r_d = atan(2 r_u tan(omega/2)) / omega          (projection)
      r_u = tan(r_d omega) / (2 tan(omega/2))          (unprojection)

  and the distorted normalised point is ``(x/z, y/z) * r_d / r_u``, so ``u = fx x_d + cx``.
  It is written here with ``atan2(2 tan(omega/2) rho, z)``, ``rho = |(x, y)|``, which is the same
  for z > 0 and extends the model smoothly to incidence angles up to 180 deg. Series handle
  ``r -> 0`` and ``omega -> 0`` (where the model becomes a pinhole).
* :class:`PinholeRadtanCamera`, OpenCV's pinhole with radial-tangential distortion
  (k1, k2, p1, p2), as in EuRoC's ``sensor.yaml``.
* :class:`EquidistantCamera`, the equidistant (Kannala-Brandt) fisheye of OpenCV's
  ``cv2.fisheye`` and Kalibr's ``equidistant`` (TUM-VI): with the incidence angle
  ``theta = atan2(|(x, y)|, z)``::

      theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)

  and the distorted normalised point ``(x, y) / |(x, y)| * theta_d``.

All satisfy the :class:`Camera` protocol. :func:`pal_fisheye_default` gives the thesis lens.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

_SMALL = 1e-4  # below this argument, the series are exact to double precision


@runtime_checkable
class Camera(Protocol):
    """What the SLAM and the simulator need from a camera model."""

    @property
    def width(self) -> int: ...

    @property
    def height(self) -> int: ...

    def project(self, points_C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3) points in C -> ((N, 2) pixels, (N,) valid)."""
        ...

    def unproject(self, uv: np.ndarray) -> np.ndarray:
        """(N, 2) pixels -> (N, 3) unit bearings in C."""
        ...


def _as_points(points_C: np.ndarray) -> np.ndarray:
    pts = np.asarray(points_C, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points_C must have shape (N, 3), got {pts.shape}")
    return pts


def _as_pixels(uv: np.ndarray) -> np.ndarray:
    pix = np.asarray(uv, dtype=np.float64)
    if pix.ndim != 2 or pix.shape[1] != 2:
        raise ValueError(f"uv must have shape (N, 2), got {pix.shape}")
    return pix


def _in_image(uv: np.ndarray, width: int, height: int) -> np.ndarray:
    u, v = uv[:, 0], uv[:, 1]
    return (u >= -0.5) & (u < width - 0.5) & (v >= -0.5) & (v < height - 0.5)


def fov_centre_gain(omega: float) -> float:
    """``2 tan(omega/2) / omega``: the FOV model's magnification at the image centre (1 at 0)."""
    if abs(omega) < _SMALL:
        return 1.0 + omega**2 / 12.0
    return 2.0 * math.tan(omega / 2.0) / omega


def _atan_ratio(q: np.ndarray) -> np.ndarray:
    """atan(q) / q, exact near 0."""
    q2 = q * q
    small = np.abs(q) < _SMALL
    safe = np.where(small, 1.0, q)
    return np.where(small, 1.0 - q2 / 3.0, np.arctan(safe) / safe)


def fov_distort_radius(r_u: np.ndarray | float, omega: float) -> np.ndarray:
    """Undistorted normalised radius -> distorted one: ``atan(2 r_u tan(omega/2)) / omega``."""
    r_u = np.asarray(r_u, dtype=np.float64)
    a = 2.0 * math.tan(omega / 2.0)
    return fov_centre_gain(omega) * r_u * _atan_ratio(a * r_u)


def fov_undistort_radius(r_d: np.ndarray | float, omega: float) -> np.ndarray:
    """Distorted normalised radius -> undistorted: ``tan(r_d omega) / (2 tan(omega/2))``."""
    r_d = np.asarray(r_d, dtype=np.float64)
    phi = omega * r_d
    small = np.abs(phi) < _SMALL
    safe = np.where(small, 1.0, phi)
    tan_ratio = np.where(small, 1.0 + phi * phi / 3.0, np.tan(safe) / safe)  # tan(phi)/phi
    return r_d * tan_ratio / fov_centre_gain(omega)


@dataclass(frozen=True)
class FovCamera:
    """Devernay-Faugeras FOV fisheye (PTAM, COLMAP ``FOV``): fx, fy, cx, cy in px, omega in rad."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    omega: float

    def __post_init__(self) -> None:
        _check_intrinsics(self)
        if not 0.0 <= self.omega < math.pi:
            raise ValueError(f"omega must be in [0, pi) rad, got {self.omega}")

    def distort_normalised(self, points_C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3) points -> ((N, 2) distorted normalised coordinates, (N,) in the model's range).

        The range is z > 0, or for omega > 0 any direction but straight backwards.
        """
        pts = _as_points(points_C)
        x, y, z = pts[:, 0], pts[:, 1], pts[:, 2]
        rho = np.hypot(x, y)
        s = fov_centre_gain(self.omega)
        a = 2.0 * math.tan(self.omega / 2.0)
        front = z > 0
        with np.errstate(divide="ignore", invalid="ignore"):
            z_safe = np.where(front, z, 1.0)
            gain_front = s / z_safe * _atan_ratio(a * rho / z_safe)
            rho_safe = np.where(rho > 0, rho, 1.0)
            omega_safe = self.omega if self.omega > 0 else 1.0
            gain_back = np.arctan2(a * rho, z) / (omega_safe * rho_safe)
        gain = np.where(front, gain_front, gain_back)
        in_range = front | ((self.omega > 0) & (rho > 0))
        xy_d = np.stack([x * gain, y * gain], axis=1)
        xy_d[~in_range] = np.nan
        return xy_d, in_range

    def project(self, points_C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        xy_d, in_range = self.distort_normalised(points_C)
        uv = np.stack([self.fx * xy_d[:, 0] + self.cx, self.fy * xy_d[:, 1] + self.cy], axis=1)
        with np.errstate(invalid="ignore"):
            valid = in_range & np.isfinite(uv).all(axis=1) & _in_image(uv, self.width, self.height)
        return uv, valid

    def unproject(self, uv: np.ndarray) -> np.ndarray:
        """Pixels -> unit bearings; NaN where ``omega * r_d >= pi`` (outside the model)."""
        pix = _as_pixels(uv)
        xd = (pix[:, 0] - self.cx) / self.fx
        yd = (pix[:, 1] - self.cy) / self.fy
        phi = self.omega * np.hypot(xd, yd)  # atan(2 tan(omega/2) tan(theta)), in [0, pi)
        sinc_phi = np.sinc(phi / math.pi)  # sin(phi)/phi, 1 at 0
        bearing = np.stack(
            [xd * sinc_phi, yd * sinc_phi, fov_centre_gain(self.omega) * np.cos(phi)], axis=1
        )
        bearing /= np.linalg.norm(bearing, axis=1, keepdims=True)
        bearing[phi >= math.pi] = np.nan
        return bearing



def _check_intrinsics(cam) -> None:
    """A positive image size and positive focal lengths, or a ValueError that says which."""
    if cam.width <= 0 or cam.height <= 0:
        raise ValueError(f"image size must be positive, got {cam.width}x{cam.height}")
    if cam.fx <= 0 or cam.fy <= 0:
        raise ValueError(f"focal lengths must be positive, got fx={cam.fx}, fy={cam.fy}")


@dataclass(frozen=True)
class PinholeRadtanCamera:
    """OpenCV pinhole with radial-tangential distortion (k1, k2, p1, p2), as in EuRoC."""

    fx: float
    fy: float
    cx: float
    cy: float
    k1: float
    k2: float
    p1: float
    p2: float
    width: int
    height: int
    undistort_iterations: int = 30

    def __post_init__(self) -> None:
        _check_intrinsics(self)

    @property
    def max_radius2(self) -> float:
        """Squared normalised radius where the radial map r (1 + k1 r^2 + k2 r^4) stops growing."""
        # d/dr [r + k1 r^3 + k2 r^5] = 1 + 3 k1 r^2 + 5 k2 r^4 = 0, smallest positive root in r^2
        roots = np.roots([5.0 * self.k2, 3.0 * self.k1, 1.0]) if self.k2 else (
            np.array([-1.0 / (3.0 * self.k1)]) if self.k1 else np.array([])
        )
        real = [r.real for r in np.atleast_1d(roots) if abs(r.imag) < 1e-12 and r.real > 0]
        return min(real) if real else math.inf

    def distort_normalised(self, xy: np.ndarray) -> np.ndarray:
        x, y = xy[:, 0], xy[:, 1]
        r2 = x * x + y * y
        radial = 1.0 + self.k1 * r2 + self.k2 * r2 * r2
        xd = x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x)
        yd = y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y
        return np.stack([xd, yd], axis=1)

    def _distortion_jacobian(self, xy: np.ndarray) -> np.ndarray:
        x, y = xy[:, 0], xy[:, 1]
        r2 = x * x + y * y
        radial = 1.0 + self.k1 * r2 + self.k2 * r2 * r2
        dradial = 2.0 * self.k1 + 4.0 * self.k2 * r2  # d radial / d(r2) * 2
        jac = np.empty((len(x), 2, 2))
        jac[:, 0, 0] = radial + x * x * dradial + 2.0 * self.p1 * y + 6.0 * self.p2 * x
        jac[:, 0, 1] = x * y * dradial + 2.0 * self.p1 * x + 2.0 * self.p2 * y
        jac[:, 1, 0] = x * y * dradial + 2.0 * self.p1 * x + 2.0 * self.p2 * y
        jac[:, 1, 1] = radial + y * y * dradial + 6.0 * self.p1 * y + 2.0 * self.p2 * x
        return jac

    def undistort_normalised(self, xy_d: np.ndarray) -> np.ndarray:
        """Invert :meth:`distort_normalised` by Newton's method (starting from xy_d)."""
        xy = xy_d.copy()
        for _ in range(self.undistort_iterations):
            residual = self.distort_normalised(xy) - xy_d
            step = np.linalg.solve(self._distortion_jacobian(xy), residual[..., None])[..., 0]
            xy -= step
            if np.max(np.abs(step), initial=0.0) < 1e-15:
                break
        return xy

    def project(self, points_C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        pts = _as_points(points_C)
        front = pts[:, 2] > 0
        z = np.where(front, pts[:, 2], 1.0)
        xy = pts[:, :2] / z[:, None]
        xy_d = self.distort_normalised(xy)
        uv = np.stack([self.fx * xy_d[:, 0] + self.cx, self.fy * xy_d[:, 1] + self.cy], axis=1)
        monotonic = (xy * xy).sum(axis=1) < self.max_radius2
        valid = front & monotonic & _in_image(uv, self.width, self.height)
        uv[~front] = np.nan
        return uv, valid

    def unproject(self, uv: np.ndarray) -> np.ndarray:
        pix = _as_pixels(uv)
        xy_d = np.stack([(pix[:, 0] - self.cx) / self.fx, (pix[:, 1] - self.cy) / self.fy], 1)
        xy = self.undistort_normalised(xy_d)
        bearing = np.concatenate([xy, np.ones((len(xy), 1))], axis=1)
        return bearing / np.linalg.norm(bearing, axis=1, keepdims=True)


@dataclass(frozen=True)
class EquidistantCamera:
    """Equidistant (Kannala-Brandt, k1..k4) fisheye, as ``cv2.fisheye`` with zero skew."""

    fx: float
    fy: float
    cx: float
    cy: float
    k1: float
    k2: float
    k3: float
    k4: float
    width: int
    height: int
    undistort_iterations: int = 30

    def __post_init__(self) -> None:
        _check_intrinsics(self)

    @property
    def max_theta(self) -> float:
        """Incidence angle (rad, at most pi) where theta_d(theta) stops growing."""
        # d theta_d / d theta = 1 + 3 k1 t^2 + 5 k2 t^4 + 7 k3 t^6 + 9 k4 t^8, t^2 = s
        roots = np.roots([9.0 * self.k4, 7.0 * self.k3, 5.0 * self.k2, 3.0 * self.k1, 1.0])
        real = [math.sqrt(r.real) for r in np.atleast_1d(roots)
                if abs(r.imag) < 1e-12 and r.real > 0]
        return min([math.pi, *real])

    def distort_theta(self, theta: np.ndarray) -> np.ndarray:
        t2 = theta * theta
        return theta * (1.0 + t2 * (self.k1 + t2 * (self.k2 + t2 * (self.k3 + t2 * self.k4))))

    def undistort_theta(self, theta_d: np.ndarray) -> np.ndarray:
        """Invert :meth:`distort_theta` by Newton's method (starting from theta_d)."""
        theta = np.array(theta_d, dtype=np.float64, copy=True)
        for _ in range(self.undistort_iterations):
            t2 = theta * theta
            slope = 1.0 + t2 * (3.0 * self.k1 + t2 * (5.0 * self.k2 + t2 * (
                7.0 * self.k3 + t2 * 9.0 * self.k4)))
            step = (self.distort_theta(theta) - theta_d) / slope
            theta -= step
            if np.max(np.abs(step), initial=0.0) < 1e-15:
                break
        return theta

    def project(self, points_C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        pts = _as_points(points_C)
        x, y, z = pts[:, 0], pts[:, 1], pts[:, 2]
        rho = np.hypot(x, y)
        theta = np.arctan2(rho, z)
        theta_d = self.distort_theta(theta)
        with np.errstate(divide="ignore", invalid="ignore"):
            gain = np.where(rho > 0, theta_d / np.where(rho > 0, rho, 1.0),
                            1.0 / np.where(z > 0, z, 1.0))
        uv = np.stack([self.fx * x * gain + self.cx, self.fy * y * gain + self.cy], axis=1)
        in_range = (theta < self.max_theta) & ((rho > 0) | (z > 0))
        uv[~in_range] = np.nan
        with np.errstate(invalid="ignore"):
            valid = in_range & _in_image(uv, self.width, self.height)
        return uv, valid

    def unproject(self, uv: np.ndarray) -> np.ndarray:
        """Pixels -> unit bearings; NaN beyond the monotonic range of theta_d."""
        pix = _as_pixels(uv)
        xd = (pix[:, 0] - self.cx) / self.fx
        yd = (pix[:, 1] - self.cy) / self.fy
        theta_d = np.hypot(xd, yd)
        theta = self.undistort_theta(theta_d)
        with np.errstate(divide="ignore", invalid="ignore"):
            k = np.where(theta_d > 0, np.sin(theta) / np.where(theta_d > 0, theta_d, 1.0), 1.0)
        bearing = np.stack([xd * k, yd * k, np.cos(theta)], axis=1)
        bearing /= np.linalg.norm(bearing, axis=1, keepdims=True)
        bearing[theta_d >= self.distort_theta(np.float64(self.max_theta))] = np.nan
        return bearing


# --- the thesis lens -------------------------------------------------------------------------

@dataclass(frozen=True)
class LensSpec:
    """Lens data sheet (thesis Table 3.1) and the omega range the thesis reports (sec. 4.1.5)."""

    width: int = 720
    height: int = 576
    hfov_deg: float = 110.0
    dfov_deg: float = 138.0
    omega_min: float = 0.93
    omega_max: float = 1.0


def fov_omega_matching(spec: LensSpec) -> float:
    """The omega for which one focal length gives both the horizontal and the diagonal FOV.

    The ratio r_d(diagonal half angle) / r_d(horizontal half angle) must equal the ratio of the
    half-diagonal to the half-width in pixels; that ratio falls monotonically with omega, so a
    bisection on [0, 3] finds it.
    """
    target = math.hypot(spec.width, spec.height) / spec.width
    th_h, th_d = math.radians(spec.hfov_deg / 2.0), math.radians(spec.dfov_deg / 2.0)

    def ratio(omega: float) -> float:
        return float(fov_distort_radius(math.tan(th_d), omega) / fov_distort_radius(
            math.tan(th_h), omega))

    lo, hi = 1e-6, 3.0
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if ratio(mid) > target:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def fov_focal_for_lens(spec: LensSpec, omega: float) -> float:
    """Least-squares focal length (px) for the horizontal and diagonal FOV at a given omega.

    The image edge at half-width w/2 must sit at incidence hfov/2 and the corner at half-diagonal
    d/2 at dfov/2: minimise sum_i (f r_d(theta_i) - R_i)^2, so f = sum(r_i R_i) / sum(r_i^2).
    """
    radii_px = np.array([spec.width / 2.0, math.hypot(spec.width, spec.height) / 2.0])
    angles = np.radians([spec.hfov_deg / 2.0, spec.dfov_deg / 2.0])
    r_d = fov_distort_radius(np.tan(angles), omega)
    return float((r_d * radii_px).sum() / (r_d * r_d).sum())


def pal_fisheye_default(spec: LensSpec | None = None) -> FovCamera:
    """The thesis camera: 720x576 PAL, 110 deg horizontal and 138 deg diagonal FOV.

    No single omega in the thesis range 0.93-1.0 fits both FOV figures exactly (that omega is
    about 0.85, from :func:`fov_omega_matching`), so omega is the matching one clamped into
    [0.93, 1.0] (0.93), and fx = fy is the least-squares focal length for both FOV figures at that
    omega (:func:`fov_focal_for_lens`, about 352.8 px; the resulting FOV edge to edge is about
    108.6 deg horizontal and 139.1 deg diagonal). The principal point is the image centre.
    """
    spec = spec or LensSpec()
    omega = min(max(fov_omega_matching(spec), spec.omega_min), spec.omega_max)
    f = fov_focal_for_lens(spec, omega)
    return FovCamera(
        width=spec.width,
        height=spec.height,
        fx=f,
        fy=f,
        cx=(spec.width - 1) / 2.0,
        cy=(spec.height - 1) / 2.0,
        omega=omega,
    )


def incidence_angle_deg(bearing_C: np.ndarray) -> np.ndarray:
    """Angle between unit bearings and the optical axis, in degrees."""
    return np.degrees(np.arccos(np.clip(np.asarray(bearing_C)[:, 2], -1.0, 1.0)))
