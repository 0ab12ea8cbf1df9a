"""Frame preprocessing (thesis sec. 6.6.2-6.6.3): corrupt-frame rejection, masks, de-interlacing.

* Corrupt frames: the sensor does not fill the PAL frame, so a clean frame has a black border.
  Transmission errors (row or frame shifts, contrast lifts, snow, lost signal) put image content
  or grey into it. A frame whose border strips hold more than ``max_nonblack_px`` pixels
  brighter than ``black_level_dn`` is rejected.
* The feature mask excludes the border and the vehicle's own parts in view (the front motor
  mounts in the top corners, thesis fig. 3.23), given as rectangles in fractions of the frame.
* De-interlacing: the two fields are 20 ms apart; the older field's rows are rebuilt from the
  newer field's neighbouring rows (``bilinear``: their mean; ``nearest``: the row below, or
  above at the last row), so the image shows one instant, the newer field's. ``none`` keeps
  the woven frame.
* Per camera: the corrupt-frame (black-border) check and the vehicle occlusion mask belong to
  nanoflie's PAL camera. :func:`options_for_source` gives the defaults per kind of source:
  ``pal`` (nanoflie's rendered flights and recordings) keeps today's options, ``euroc`` and
  ``tumvi`` (global-shutter cameras that fill the frame) turn both off. A rejected frame is
  counted by reason in :attr:`Preprocessor.rejected`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal

import numpy as np

from nanoflie.estimation.vislam.options import PreprocessOptions

SourceKind = Literal["pal", "euroc", "tumvi"]
SOURCE_KINDS: tuple[str, ...] = ("pal", "euroc", "tumvi")




@dataclass(frozen=True)
class PreprocessResult:
    image: np.ndarray | None  # de-interlaced uint8 grey, None when rejected
    corrupt: bool
    nonblack_px: int


def border_strips_mask(shape: tuple[int, int], opts: PreprocessOptions) -> np.ndarray:
    """(H, W) bool: the border strips the corrupt-frame test counts."""
    h, w = shape
    m = np.zeros((h, w), bool)
    m[:, : opts.strip_left_px] = True
    m[:, w - opts.strip_right_px :] = True
    m[: opts.strip_top_px, :] = True
    m[h - opts.strip_bottom_px :, :] = True
    return m


def count_nonblack(image: np.ndarray, strips: np.ndarray, black_level_dn: int) -> int:
    """Number of pixels in ``strips`` brighter than ``black_level_dn``."""
    grey = image if image.ndim == 2 else image.max(axis=2)
    return int(np.count_nonzero(grey[strips] > black_level_dn))


def feature_mask(shape: tuple[int, int], opts: PreprocessOptions) -> np.ndarray:
    """(H, W) bool: where features may be detected (inside the border, off the vehicle)."""
    h, w = shape
    left, right, top, bottom = opts.border_margin_px
    m = np.zeros((h, w), bool)
    m[top : h - bottom, left : w - right] = True
    for x0, y0, x1, y1 in opts.occlusion:
        m[round(y0 * h) : round(y1 * h), round(x0 * w) : round(x1 * w)] = False
    return m


def deinterlace(image: np.ndarray, method: str, older_parity: int) -> np.ndarray:
    """Rebuild the rows of the older field (parity 0: even rows) from the newer field."""
    if method == "none":
        return image
    if method not in ("bilinear", "nearest"):
        raise ValueError(f"unknown deinterlace method {method!r}; allowed: bilinear, nearest, none")
    h = image.shape[0]
    out = image.copy()
    rows = np.arange(older_parity, h, 2)
    above = np.clip(rows - 1, 0, h - 1)
    below = np.clip(rows + 1, 0, h - 1)
    # at the frame edges one neighbour is missing (clipped onto an older row): use the other
    above = np.where(above % 2 == older_parity, below, above)
    below = np.where(below % 2 == older_parity, above, below)
    if method == "nearest":
        out[rows] = image[below]
    else:
        mean = (image[above].astype(np.uint16) + image[below].astype(np.uint16) + 1) >> 1
        out[rows] = mean.astype(np.uint8)
    return out


def options_for_source(kind: str, base: PreprocessOptions | None = None,
                       pal_checks: bool | None = None) -> PreprocessOptions:
    """``base`` (default: :class:`PreprocessOptions`) with the per-source defaults applied.

    ``pal`` leaves ``base`` as it is. ``euroc`` and ``tumvi`` turn the corrupt-frame check off
    and drop the occlusion rectangles of nanoflie's airframe. ``pal_checks`` (True / False)
    overrides the corrupt-frame check for any kind.
    """
    if kind not in SOURCE_KINDS:
        raise ValueError(f"unknown source kind {kind!r}; allowed: {', '.join(SOURCE_KINDS)}")
    opts = base or PreprocessOptions()
    if kind != "pal":
        opts = dataclasses.replace(opts, reject_corrupt=False, occlusion=())
    if pal_checks is not None:
        opts = dataclasses.replace(opts, reject_corrupt=bool(pal_checks))
    return opts


class Preprocessor:
    """Applies :class:`PreprocessOptions` to frames and counts what it rejects."""

    def __init__(self, options: PreprocessOptions | None = None):
        self.options = options or PreprocessOptions()
        self._shape: tuple[int, int] | None = None
        self._strips: np.ndarray | None = None
        self.mask: np.ndarray | None = None
        self.frames = 0
        self.corrupt = 0
        self.rejected: dict[str, int] = {}  # reason -> frames

    def _prepare(self, shape: tuple[int, int]) -> None:
        if self._shape != shape:
            self._shape = shape
            self._strips = border_strips_mask(shape, self.options)
            self.mask = feature_mask(shape, self.options)

    def __call__(self, image: np.ndarray, interlaced: bool = True) -> PreprocessResult:
        opts = self.options
        if image.ndim == 3:
            image = (image.astype(np.float32) @ np.array([0.299, 0.587, 0.114], np.float32)
                     ).astype(np.uint8)
        self._prepare(image.shape[:2])
        self.frames += 1
        nonblack = count_nonblack(image, self._strips, opts.black_level_dn)
        if opts.reject_corrupt and nonblack > opts.max_nonblack_px:
            self.corrupt += 1
            self.rejected["corrupt_border"] = self.rejected.get("corrupt_border", 0) + 1
            return PreprocessResult(None, True, nonblack)
        if interlaced:
            image = deinterlace(image, opts.deinterlace, 0 if opts.older_field == "even" else 1)
        return PreprocessResult(image, False, nonblack)
