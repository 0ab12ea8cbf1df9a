"""Detection overlay like thesis fig. 6.8a: colour-mapped depth, segmentation and detections."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from nanoflie.estimation.kinect.detector import Detection


def colorize_depth(depth_m: np.ndarray, min_m: float = 0.5, max_m: float = 4.5) -> np.ndarray:
    """BGR image of depth (near bright/warm, far cold); invalid pixels black."""
    z = np.asarray(depth_m, dtype=np.float32)
    ok = np.isfinite(z) & (z > 0)
    norm = np.zeros(z.shape, np.uint8)
    norm[ok] = np.clip(255.0 * (max_m - z[ok]) / (max_m - min_m), 0, 255).astype(np.uint8)
    img = cv2.applyColorMap(norm, cv2.COLORMAP_JET)
    img[~ok] = 0
    return img


def draw_detections(
    depth_m: np.ndarray,
    detections: Sequence[Detection],
    chosen: Detection | None = None,
    foreground: np.ndarray | None = None,
    rejected: Sequence[Detection] = (),
    min_m: float = 0.5,
    max_m: float = 4.5,
) -> np.ndarray:
    """Overlay: foreground tinted white, accepted detections green (chosen thick), rejected red.

    Each detection is labelled with its depth (m), radius (px) and distance from the background
    (m), as in the thesis figure.
    """
    img = colorize_depth(depth_m, min_m, max_m)
    if foreground is not None:
        fg = np.asarray(foreground) > 0
        img[fg] = (0.5 * img[fg] + 127).astype(np.uint8)
    font = cv2.FONT_HERSHEY_SIMPLEX
    red, green = (0, 0, 255), (0, 255, 0)
    for det, colour in [(d, red) for d in rejected] + [(d, green) for d in detections]:
        centre = (int(round(det.u)), int(round(det.v)))
        r = max(2, int(round(det.radius_px)))
        thick = 3 if det is chosen else 1
        cv2.circle(img, centre, r, colour, thick, cv2.LINE_AA)
        cv2.drawMarker(img, centre, colour, cv2.MARKER_CROSS, 2 * r + 6, 1)
        text = f"{det.depth_m:.2f} {det.radius_px:.1f} {det.background_distance_m:.2f}"
        org = (centre[0] + r + 4, centre[1] - r)
        cv2.putText(img, text, org, font, 0.45, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(img, text, org, font, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
    cv2.putText(img, "depth m / radius px / dist. from background m", (8, 18), font, 0.45,
                (255, 255, 255), 1, cv2.LINE_AA)
    return img
