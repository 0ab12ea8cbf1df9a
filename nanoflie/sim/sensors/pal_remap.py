"""Fisheye images from a pinhole renderer: an oversized pinhole view remapped by the FOV model.

The pinhole view is sized from the camera model: its half extents ``tan_half_x``/``tan_half_y``
are the largest |x/z|, |y/z| over the outline of the fisheye image, or of its active part when
the black border is on (plus a margin of a few pixels), and its focal length is
``pinhole_scale`` times the fisheye's centre focal length ``fx * 2 tan(omega/2) / omega``. For
the thesis lens at ``pinhole_scale`` 0.55 this is 882 x 708 px (354 rows per field) at a
vertical FOV of about 119 deg for the whole image, and 728 x 596 px (298 rows, 110 deg) inside
the default border, 30 % fewer pixels (docs/facts.md: about 1284x963 at 115 deg at full centre
resolution). The centre is undersampled by 1/``pinhole_scale``, like the soft
image of the cheap lens and the analog link (about 5 MHz luma, some 500 px a line); 0.55 was
chosen by measurement, as the largest that keeps a textured room near the 25 ms budget on the
2-core software renderer (the render is fill-bound). The periphery is oversampled up to 5x
radially, so the remap supersamples (``supersample`` x the output grid) and averages with
``cv2.resize(INTER_AREA)``.

Per field: an interlaced field holds every other row, so it needs only half the vertical
sampling. Each field renders the same pinhole frustum at half height (``field_height`` rows,
non-square pixels), and its maps sample only that field's rows (v = 2 y_field + parity). Two
fields then cost about one full frame.

Renderers read OpenGL rows bottom-up: ``remap_field(..., bottom_up=True)`` uses maps with the
rows flipped, so no flipped copy of the render is made.

Pixel conventions: OpenCV (centre of the top-left pixel at (0, 0)), in both images. A pinhole
pixel (col, row) of an image ``w`` x ``h`` looks along x/z = tan_half_x (2 (col + 0.5)/w - 1) and
y/z = tan_half_y (2 (row + 0.5)/h - 1), y down, as OpenGL's frustum with the image flipped to
row 0 at the top.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from nanoflie.core.geometry.camera_models import FovCamera, fov_centre_gain
from nanoflie.sim.sensors.options import RemapOptions

_OUTSIDE = -1000.0  # map coordinate that samples the constant border (black)




@dataclass(frozen=True)
class PinholeView:
    """The oversized pinhole frustum: full-frame size and the per-field height."""

    width: int
    height: int
    tan_half_x: float
    tan_half_y: float

    @property
    def field_height(self) -> int:
        return self.height // 2

    @property
    def fovy_deg(self) -> float:
        return math.degrees(2.0 * math.atan(self.tan_half_y))

    @property
    def fovx_deg(self) -> float:
        return math.degrees(2.0 * math.atan(self.tan_half_x))

    def pixels(self, bearings_C: np.ndarray, height: int) -> tuple[np.ndarray, np.ndarray]:
        """Bearings -> (col, row) in a render of this frustum ``height`` rows tall."""
        z = bearings_C[..., 2]
        col = (bearings_C[..., 0] / z / self.tan_half_x + 1.0) * self.width / 2.0 - 0.5
        row = (bearings_C[..., 1] / z / self.tan_half_y + 1.0) * height / 2.0 - 0.5
        return col, row


def fisheye_outline(camera: FovCamera) -> np.ndarray:
    """(N, 2) pixel coordinates along the outer edge of the fisheye image."""
    us = np.linspace(-0.5, camera.width - 0.5, 4 * camera.width)
    vs = np.linspace(-0.5, camera.height - 0.5, 4 * camera.height)
    top = np.stack([us, np.full_like(us, -0.5)], 1)
    bottom = np.stack([us, np.full_like(us, camera.height - 0.5)], 1)
    left = np.stack([np.full_like(vs, -0.5), vs], 1)
    right = np.stack([np.full_like(vs, camera.width - 0.5), vs], 1)
    return np.concatenate([top, bottom, left, right])


def active_outline(active_mask: np.ndarray) -> np.ndarray:
    """(N, 2) pixel coordinates of the corners of the active pixels on the mask's edge."""
    mask = np.asarray(active_mask, bool)
    if not mask.any():
        raise ValueError("active_mask has no active pixel")
    padded = np.pad(mask, 1)
    inner = (padded[1:-1, 1:-1] & padded[:-2, 1:-1] & padded[2:, 1:-1] & padded[1:-1, :-2]
             & padded[1:-1, 2:])
    vs, us = np.nonzero(mask & ~inner)
    corners = [np.stack([us + du, vs + dv], 1) for du in (-0.5, 0.5) for dv in (-0.5, 0.5)]
    return np.concatenate(corners).astype(float)


def pinhole_view_for(camera: FovCamera, options: RemapOptions,
                     active_mask: np.ndarray | None = None) -> PinholeView:
    """The smallest pinhole frustum (plus margin) that covers the fisheye image.

    With ``active_mask`` only the active pixels need covering: the black border hides the
    outermost, most oversampled part of the view (30 % of the render for the default border).
    """
    outline = fisheye_outline(camera) if active_mask is None else active_outline(active_mask)
    bearings = camera.unproject(outline)
    incidence = np.degrees(np.arccos(np.clip(bearings[:, 2], -1.0, 1.0)))
    if not np.all(np.isfinite(incidence)) or incidence.max() > options.max_incidence_deg:
        raise ValueError(
            f"the fisheye sees up to {np.nanmax(incidence):.1f} deg off axis, more than a pinhole "
            f"render covers (max_incidence_deg {options.max_incidence_deg}); lower omega or "
            "raise fx"
        )
    tx = float(np.max(np.abs(bearings[:, 0] / bearings[:, 2])))
    ty = float(np.max(np.abs(bearings[:, 1] / bearings[:, 2])))
    gain = fov_centre_gain(camera.omega) * options.pinhole_scale
    fpx, fpy = camera.fx * gain, camera.fy * gain
    # even sizes, so the per-field half height is exact
    width = 2 * math.ceil(tx * fpx + options.margin_px)
    height = 2 * math.ceil(ty * fpy + options.margin_px)
    return PinholeView(width, height, width / (2.0 * fpx), height / (2.0 * fpy))


class FisheyeRemap:
    """Precomputed fixed-point maps from the pinhole render to each fisheye field.

    ``active_mask`` (H, W) bool marks where the sensor images the scene; elsewhere the maps
    sample black, so the black border costs nothing per frame.
    """

    def __init__(self, camera: FovCamera, options: RemapOptions | None = None,
                 active_mask: np.ndarray | None = None):
        self.camera = camera
        self.options = options or RemapOptions()
        if active_mask is not None and active_mask.shape != (camera.height, camera.width):
            raise ValueError(f"active_mask must be {(camera.height, camera.width)}, got "
                             f"{active_mask.shape}")
        self.view = pinhole_view_for(camera, self.options, active_mask)
        self.active_mask = active_mask
        self.field_shape = (camera.height // 2, camera.width)
        k = self.options.supersample
        self.grid_shape = (round(self.field_shape[0] * k), round(self.field_shape[1] * k))
        # [bottom_up][parity]: bottom-up maps read OpenGL's rows directly (no flip copy)
        self._field_maps = [[self._maps(parity, bottom_up) for parity in (0, 1)]
                            for bottom_up in (False, True)]
        self._frame_maps: tuple[np.ndarray, np.ndarray] | None = None

    def _sample_grid(self, n_out: int, n_grid: int) -> np.ndarray:
        """Output-pixel coordinates of the supersampled grid's sample centres."""
        return (np.arange(n_grid) + 0.5) * n_out / n_grid - 0.5

    def _maps_for(self, u: np.ndarray, v: np.ndarray, height: int,
                  bottom_up: bool = False) -> tuple[np.ndarray, ...]:
        bearings = self.camera.unproject(np.stack([u.ravel(), v.ravel()], 1))
        col, row = self.view.pixels(bearings, height)
        col, row = col.reshape(u.shape), row.reshape(u.shape)
        if bottom_up:
            row = (height - 1) - row
        if self.active_mask is not None:
            ui = np.clip(np.rint(u).astype(int), 0, self.camera.width - 1)
            vi = np.clip(np.rint(v).astype(int), 0, self.camera.height - 1)
            inactive = ~self.active_mask[vi, ui]
            col[inactive] = _OUTSIDE
            row[inactive] = _OUTSIDE
        return cv2.convertMaps(col.astype(np.float32), row.astype(np.float32), cv2.CV_16SC2)

    def _maps(self, parity: int, bottom_up: bool) -> tuple[np.ndarray, ...]:
        ys = self._sample_grid(self.field_shape[0], self.grid_shape[0])
        us = self._sample_grid(self.field_shape[1], self.grid_shape[1])
        u, y_field = np.meshgrid(us, ys)
        return self._maps_for(u, 2.0 * y_field + parity, self.view.field_height, bottom_up)

    def _remap(self, src: np.ndarray, maps: tuple[np.ndarray, ...],
               out_shape: tuple[int, int]) -> np.ndarray:
        out = cv2.remap(src, maps[0], maps[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                        borderValue=0)
        if out.shape[:2] != out_shape:
            out = cv2.resize(out, (out_shape[1], out_shape[0]), interpolation=cv2.INTER_AREA)
        return out

    def remap_field(self, pinhole_field: np.ndarray, parity: int,
                    bottom_up: bool = False) -> np.ndarray:
        """A half-height pinhole render (field_height x width) -> the 288-row fisheye field.

        ``bottom_up``: the render's row 0 is the bottom of the view (as OpenGL reads it).
        """
        expected = (self.view.field_height, self.view.width)
        if pinhole_field.shape[:2] != expected:
            raise ValueError(f"pinhole field must be {expected}, got {pinhole_field.shape[:2]}")
        return self._remap(pinhole_field, self._field_maps[bool(bottom_up)][parity],
                           self.field_shape)

    def remap_frame(self, pinhole_frame: np.ndarray) -> np.ndarray:
        """A full-height pinhole render -> a progressive fisheye frame (for previews)."""
        expected = (self.view.height, self.view.width)
        if pinhole_frame.shape[:2] != expected:
            raise ValueError(f"pinhole frame must be {expected}, got {pinhole_frame.shape[:2]}")
        shape = (self.camera.height, self.camera.width)
        if self._frame_maps is None:
            k = self.options.supersample
            grid = (round(shape[0] * k), round(shape[1] * k))
            u, v = np.meshgrid(self._sample_grid(shape[1], grid[1]),
                               self._sample_grid(shape[0], grid[0]))
            self._frame_maps = self._maps_for(u, v, self.view.height)
        return self._remap(pinhole_frame, self._frame_maps, shape)
