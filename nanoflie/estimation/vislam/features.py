"""Front end: FAST corners on a grid with per-cell thresholds, over an image pyramid, and
BRIEF (ORB) descriptors steered by the IMU roll (thesis sec. 4.1.2, 6.6).

FAST runs once per pyramid level at the lowest of the cell thresholds; each grid cell keeps
its strongest corners whose score reaches the cell's own threshold, which then moves up when
the cell gives more than ``cell_max`` corners and down when it gives fewer than ``cell_min``.
Descriptors are ORB's rBRIEF with every keypoint's angle set from the camera roll about its
optical axis, quantised to ``roll_step_deg``: features on frames rolled differently compare
un-rotated, and no per-feature orientation is estimated.

Camera models: :class:`~nanoflie.core.geometry.camera_models.FovCamera` for the PAL fisheye and
:class:`~nanoflie.core.geometry.camera_models.PinholeRadtanCamera` for EuRoC; both turn pixels
into unit bearings in the camera frame C.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from nanoflie.core.geometry.camera_models import Camera
from nanoflie.estimation.vislam.options import FeatureOptions


@dataclass(frozen=True)
class Features:
    """Corners of one frame: level-0 pixels, bearings in C, 32-byte descriptors."""

    uv: np.ndarray  # (N, 2) float64
    level: np.ndarray  # (N,) int
    desc: np.ndarray  # (N, 32) uint8
    f_C: np.ndarray  # (N, 3) unit bearings

    def __len__(self) -> int:
        return len(self.uv)


def camera_roll_deg(R_CtoW: np.ndarray) -> float:
    """Rotation of the camera about its optical axis, from the gravity direction in C.

    Zero when world down projects onto the image's +y (down) axis.
    """
    down_C = R_CtoW.T @ np.array([0.0, 0.0, -1.0])
    return math.degrees(math.atan2(down_C[0], down_C[1]))


def steering_angle_deg(roll_deg: float, step_deg: float) -> float:
    """ORB keypoint angle that un-rotates the image content of a camera rolled by ``roll_deg``."""
    angle = -roll_deg
    if step_deg > 0:
        angle = step_deg * round(angle / step_deg)
    return angle % 360.0


class FeatureExtractor:
    """Grid-adaptive FAST plus IMU-steered ORB descriptors."""

    def __init__(self, camera: Camera, options: FeatureOptions | None = None):
        self.options = opts = options or FeatureOptions()
        self.camera = camera
        self._thresholds = np.full((opts.levels, opts.grid_rows, opts.grid_cols),
                                   opts.threshold_init, np.int32)
        self._fast = cv2.FastFeatureDetector_create(threshold=opts.threshold_min,
                                                    nonmaxSuppression=True)
        self._orb = cv2.ORB_create(nlevels=opts.levels, scaleFactor=opts.scale, edgeThreshold=19,
                                   patchSize=31, fastThreshold=opts.threshold_min)
        self._masks: dict[tuple[int, int, int], np.ndarray] = {}

    def _level_mask(self, mask: np.ndarray | None, level: int, shape: tuple[int, int]):
        if mask is None:
            return None
        key = (level, *shape)
        if key not in self._masks:
            self._masks[key] = cv2.resize(mask.astype(np.uint8), (shape[1], shape[0]),
                                          interpolation=cv2.INTER_NEAREST).astype(bool)
        return self._masks[key]

    def _detect_level(self, img: np.ndarray, level: int, mask: np.ndarray | None) -> np.ndarray:
        """(K, 3) rows of x, y, score kept on this level (level pixels)."""
        opts = self.options
        th = self._thresholds[level]
        self._fast.setThreshold(int(th.min()))  # the lowest cell threshold: nothing is missed
        kps = self._fast.detect(img, None)
        h, w = img.shape
        if not kps:
            self._thresholds[level] = np.maximum(th - opts.threshold_step, opts.threshold_min)
            return np.zeros((0, 3))
        pts = np.empty((len(kps), 3))
        pts[:, :2] = cv2.KeyPoint_convert(kps)
        pts[:, 2] = [k.response for k in kps]
        lm = self._level_mask(mask, level, (h, w))
        border = 16  # ORB's patch must fit
        xi, yi = pts[:, 0].astype(int), pts[:, 1].astype(int)
        ok = (xi >= border) & (xi < w - border) & (yi >= border) & (yi < h - border)
        if lm is not None:
            ok &= lm[np.clip(yi, 0, h - 1), np.clip(xi, 0, w - 1)]
        pts = pts[ok]
        col = np.minimum((pts[:, 0] * opts.grid_cols / w).astype(int), opts.grid_cols - 1)
        row = np.minimum((pts[:, 1] * opts.grid_rows / h).astype(int), opts.grid_rows - 1)
        cell = row * opts.grid_cols + col
        passed = pts[:, 2] >= th.ravel()[cell]
        counts = np.bincount(cell[passed], minlength=opts.grid_rows * opts.grid_cols)
        # strongest first within each cell, at most cell_max per cell
        order = np.lexsort((-pts[:, 2], cell))
        order = order[passed[order]]
        c_sorted = cell[order]
        starts = np.searchsorted(c_sorted, c_sorted, side="left")
        rank = np.arange(len(order)) - starts
        keep = order[rank < opts.cell_max]
        flat = th.ravel()
        flat = np.where(counts > opts.cell_max, flat + opts.threshold_step, flat)
        flat = np.where(counts < opts.cell_min, flat - opts.threshold_step, flat)
        self._thresholds[level] = np.clip(flat, opts.threshold_min,
                                          opts.threshold_max).reshape(th.shape)
        return pts[keep]

    def extract(self, image: np.ndarray, mask: np.ndarray | None, roll_deg: float) -> Features:
        """Corners and descriptors of a grey uint8 image; ``roll_deg`` from the IMU."""
        opts = self.options
        img = image
        if opts.blur_ksize:
            img = cv2.GaussianBlur(img, (opts.blur_ksize | 1, opts.blur_ksize | 1), 0)
        angle = steering_angle_deg(roll_deg, opts.roll_step_deg)
        keypoints: list[cv2.KeyPoint] = []
        level_img = img
        for level in range(opts.levels):
            if level:
                s = opts.scale**level
                size = (round(img.shape[1] / s), round(img.shape[0] / s))
                level_img = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
            pts = self._detect_level(level_img, level, mask)
            s = opts.scale**level
            keypoints.extend(cv2.KeyPoint(float(x * s), float(y * s), 31.0 * s, angle,
                                          float(r), level) for x, y, r in pts)
        if not keypoints:
            return _empty()
        kps, desc = self._orb.compute(image, keypoints)
        if desc is None or not kps:
            return _empty()
        uv = np.array([k.pt for k in kps], np.float64)
        level = np.array([k.octave for k in kps], int)
        f_C = self.camera.unproject(uv)
        ok = np.isfinite(f_C).all(axis=1)
        return Features(uv[ok], level[ok], desc[ok], f_C[ok])


def _empty() -> Features:
    return Features(np.zeros((0, 2)), np.zeros(0, int), np.zeros((0, 32), np.uint8),
                    np.zeros((0, 3)))
