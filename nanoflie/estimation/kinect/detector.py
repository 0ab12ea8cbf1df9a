"""Crazyflie detection in a depth image against a static background (thesis sec. 6.5.2).

1. Foreground: F = (B - min(I, B) >= delta_min) on valid pixels of I, then a morphological
   opening. The thesis prints eq. 6.3 as I - min(I, B), which is non-zero only *behind* the
   background; a quadrotor is always in front of it, so the distance from the background is
   B - min(I, B) = max(B - I, 0), the quantity the thesis overlays in fig. 6.8a. Invalid pixels
   of I (NaN, inf, 0) are never foreground.
2. Components: repeat until the distance transform is below ``min_radius_px``: take its maximum
   (centre u, v; radius), compute depth (median of valid foreground depth in a small disk), the
   distance from the background and the 3-D point p_K (eq. 6.6), then flood-fill the component
   away (cv2.floodFill on the mask) and clear it from the distance image.
3. Filter by metric size (radius_px z / f) and depth range, and pick one (``selection``).

The DT maximum measures to the centre of the nearest background pixel, half a pixel beyond
the edge; ``radius_px`` is reported with that half pixel removed.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from nanoflie.core.errors import FrameError
from nanoflie.core.geometry.kinect_intrinsics import KINECT_V1, KinectIntrinsics
from nanoflie.estimation.kinect.options import DetectorOptions, Selection


@dataclass(frozen=True, slots=True)
class Detection:
    u: float  # full-resolution pixel column of the centre
    v: float
    radius_px: float
    depth_m: float
    background_distance_m: float  # B - I at the centre
    p_K: np.ndarray  # (3,) in the Kinect frame K (OpenCV axes)
    radius_m: float
    accepted: bool  # passed the size and depth filters


@dataclass(frozen=True, slots=True)
class DetectionResult:
    detections: list[Detection]  # accepted, in the order found (largest radius first)
    rejected: list[Detection]
    chosen: Detection | None
    foreground: np.ndarray  # (H, W) uint8 0/1 after the opening, full resolution


def foreground_mask(
    depth_m: np.ndarray, background_m: np.ndarray, delta_min_m: float
) -> np.ndarray:
    """uint8 0/1 mask of valid pixels at least ``delta_min_m`` in front of the background."""
    diff = background_m - depth_m  # NaN for NaN, -inf for inf; 0 is caught below
    with np.errstate(invalid="ignore"):
        fg = diff >= np.float32(delta_min_m)
        fg &= depth_m > 0.0
    return fg.view(np.uint8)


def select(
    detections: list[Detection], strategy: Selection, previous_p_K: np.ndarray | None = None
) -> Detection | None:
    """Pick one detection; ``nearest_previous`` falls back to the furthest from background."""
    if not detections:
        return None
    if strategy == "nearest_previous" and previous_p_K is not None:
        prev = np.asarray(previous_p_K, float)
        return min(detections, key=lambda d: float(np.linalg.norm(d.p_K - prev)))
    if strategy == "nearest_camera":
        return min(detections, key=lambda d: float(np.linalg.norm(d.p_K)))
    return max(detections, key=lambda d: d.background_distance_m)


def merge_parts(
    detections: list[Detection], distance_m: float, intrinsics: KinectIntrinsics
) -> list[Detection]:
    """Merge detections whose 3-D points chain within ``distance_m`` into one per cluster.

    Without a paper marker, a Crazyflie seen from above segments into its rotor discs; their
    area-weighted (radius^2) mean is the body centre. The merged radius is the largest part's,
    the background distance the largest. Clusters keep the order of their first member.
    """
    n = len(detections)
    label = list(range(n))

    def root(i: int) -> int:
        while label[i] != i:
            label[i] = label[label[i]]
            i = label[i]
        return i

    for i in range(n):
        for j in range(i + 1, n):
            if np.linalg.norm(detections[i].p_K - detections[j].p_K) <= distance_m:
                label[root(j)] = root(i)
    groups: dict[int, list[Detection]] = {}
    for i, d in enumerate(detections):
        groups.setdefault(root(i), []).append(d)
    out = []
    for parts in groups.values():
        if len(parts) == 1:
            out.append(parts[0])
            continue
        w = np.array([d.radius_px**2 for d in parts])
        w /= w.sum()
        p_K = np.sum([wi * d.p_K for wi, d in zip(w, parts, strict=True)], axis=0)
        u, v, z = intrinsics.project(p_K)
        big = max(parts, key=lambda d: d.radius_px)
        out.append(Detection(u=float(u), v=float(v), radius_px=big.radius_px, depth_m=float(z),
                             background_distance_m=max(d.background_distance_m for d in parts),
                             p_K=p_K, radius_m=big.radius_m, accepted=True))
    return out


class Detector:
    """Stateless apart from preallocated kernels; ``detect`` runs one frame."""

    def __init__(self, opts: DetectorOptions | None = None) -> None:
        self.opts = opts or DetectorOptions()
        k = self.opts.opening_px
        self._kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)) if k > 1 else None

    def detect(
        self,
        depth_m: np.ndarray,
        background_m: np.ndarray,
        previous_p_K: np.ndarray | None = None,
    ) -> DetectionResult:
        o = self.opts
        z = np.asarray(depth_m, dtype=np.float32)
        if z.shape != background_m.shape:
            raise FrameError(f"depth {z.shape} and background {background_m.shape} differ in "
                             "shape; rebuild the background for this sensor")
        fg = foreground_mask(z, background_m, o.delta_min_m)
        if self._kernel is not None:
            fg = cv2.morphologyEx(fg, cv2.MORPH_OPEN, self._kernel)
        work = fg
        s = o.downsample
        if s > 1:
            h, w = fg.shape
            work = cv2.resize(fg, (w // s, h // s), interpolation=cv2.INTER_NEAREST)
        found = self._components(work.copy(), z, fg, background_m)
        accepted = [d for d in found if d.accepted]
        rejected = [d for d in found if not d.accepted]
        if o.merge_distance_m > 0.0 and len(accepted) > 1:
            accepted = merge_parts(accepted, o.merge_distance_m, o.intrinsics)
        chosen = select(accepted, o.selection, previous_p_K)
        return DetectionResult(accepted, rejected, chosen, fg)

    def _components(
        self, work: np.ndarray, z: np.ndarray, fg: np.ndarray, background_m: np.ndarray
    ) -> list[Detection]:
        o = self.opts
        if not work.any():
            return []
        dist = cv2.distanceTransform(work, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        s = o.downsample
        out: list[Detection] = []
        while len(out) < o.max_components:
            _, max_val, _, (uc, vc) = cv2.minMaxLoc(dist)
            if max_val * s < o.min_radius_px:
                break
            u = s * uc + 0.5 * (s - 1)
            v = s * vc + 0.5 * (s - 1)
            radius_px = s * (max_val - 0.5)
            out.append(self._measure(u, v, radius_px, z, fg, background_m))
            _, _, _, (x, y, w, h) = cv2.floodFill(work, None, (uc, vc), 0, flags=8)
            sub = dist[y : y + h, x : x + w]
            sub[work[y : y + h, x : x + w] == 0] = 0.0
        return out

    def _measure(
        self, u: float, v: float, radius_px: float, z: np.ndarray, fg: np.ndarray,
        background_m: np.ndarray,
    ) -> Detection:
        o = self.opts
        k: KinectIntrinsics = o.intrinsics if o.intrinsics is not None else KINECT_V1
        r = max(0.5, min(o.depth_disk_px, 0.7 * radius_px))
        h, w = z.shape
        ui, vi = int(round(u)), int(round(v))
        ri = int(np.ceil(r))
        x0, x1 = max(ui - ri, 0), min(ui + ri + 1, w)
        y0, y1 = max(vi - ri, 0), min(vi + ri + 1, h)
        yy, xx = np.mgrid[y0:y1, x0:x1]
        disk = (xx - u) ** 2 + (yy - v) ** 2 <= r * r
        patch = z[y0:y1, x0:x1]
        sel = disk & (fg[y0:y1, x0:x1] > 0) & np.isfinite(patch) & (patch > 0)
        depth = float(np.median(patch[sel])) if sel.any() else float("nan")
        vi_c, ui_c = min(max(vi, 0), h - 1), min(max(ui, 0), w - 1)
        bg_dist = float(background_m[vi_c, ui_c]) - depth
        p_K = k.backproject(u, v, depth)
        if o.surface_to_centre_m != 0.0 and np.all(np.isfinite(p_K)):
            p_K = p_K + o.surface_to_centre_m * p_K / np.linalg.norm(p_K)
        radius_m = radius_px * depth / k.fx
        ok = (
            np.isfinite(depth)
            and o.min_depth_m <= depth <= o.max_depth_m
            and o.min_radius_m <= radius_m <= o.max_radius_m
        )
        return Detection(u=u, v=v, radius_px=radius_px, depth_m=depth,
                         background_distance_m=bg_dist, p_K=p_K, radius_m=radius_m,
                         accepted=bool(ok))
