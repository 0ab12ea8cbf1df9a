"""The analog PAL image chain as pure functions: interlacing, noise, border, motor interference.

Every function takes an options dataclass and, where it draws, an explicit
``numpy.random.Generator``. Images are uint8, (H, W) grey or (H, W, 3) RGB. Transmission
corruption lives in :mod:`nanoflie.sim.sensors.pal_corruption`.

Numbers (docs/facts.md "PAL camera and lens", thesis sec. 3.3.1-3.3.3, 6.6.2):

* 576i50: two 288-row fields 20 ms apart, woven into a 720x576 frame; the even rows are older.
* CCTV-class SNR of at least 50 dB: sigma = 255 / 10^(SNR/20), about 0.8 DN.
* The sensor does not fill the PAL frame: a black border the corrupt-frame detector looks at.
* Without the 5 V regulator, motor noise on the supply shows as flickering dark horizontal bars
  that change with thrust, and the whole image moves up and down.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from nanoflie.sim.sensors.options import (
    BorderOptions,
    InterferenceOptions,
    NoiseOptions,
)

FieldParity = Literal["even", "odd"]


# --- interlacing -------------------------------------------------------------------------------

def field_rows(parity: int) -> slice:
    """Rows of a full frame that field ``parity`` (0 = even rows, 1 = odd rows) holds."""
    if parity not in (0, 1):
        raise ValueError(f"parity must be 0 (even rows) or 1 (odd rows), got {parity!r}")
    return slice(parity, None, 2)


def weave(older_field: np.ndarray, newer_field: np.ndarray,
          older_rows: FieldParity = "even") -> np.ndarray:
    """Interleave two fields of equal shape into a frame of twice the height."""
    if older_field.shape != newer_field.shape or older_field.dtype != newer_field.dtype:
        raise ValueError(f"fields differ: {older_field.shape} {older_field.dtype} vs "
                         f"{newer_field.shape} {newer_field.dtype}")
    if older_rows not in ("even", "odd"):
        raise ValueError(f"older_rows must be 'even' or 'odd', got {older_rows!r}")
    older_parity = 0 if older_rows == "even" else 1
    frame = np.empty((2 * older_field.shape[0],) + older_field.shape[1:], older_field.dtype)
    frame[field_rows(older_parity)] = older_field
    frame[field_rows(1 - older_parity)] = newer_field
    return frame


# --- sensor noise ------------------------------------------------------------------------------





def _pre_rounding_sigma(sigma_dn: float) -> float:
    # rounding to integers adds variance 1/12 (for sigma above ~0.4 DN)
    return math.sqrt(max(sigma_dn * sigma_dn - 1.0 / 12.0, 0.0))


def draw_noise(shape: tuple[int, ...], sigma_dn: float, rng: np.random.Generator) -> np.ndarray:
    """Integer Gaussian noise (int16) whose std, rounding included, is ``sigma_dn``."""
    noise = rng.standard_normal(shape, dtype=np.float32) * _pre_rounding_sigma(sigma_dn)
    return np.rint(noise).astype(np.int16)


def add_noise(image: np.ndarray, noise: np.ndarray) -> np.ndarray:
    """image + noise, clipped to 0..255, as uint8."""
    out = image.astype(np.int16)
    out += noise
    np.clip(out, 0, 255, out=out)
    return out.astype(np.uint8)


def add_sensor_noise(image: np.ndarray, options: NoiseOptions,
                     rng: np.random.Generator) -> np.ndarray:
    """Fresh Gaussian noise at ``options.snr_db`` on every pixel (exact; about 4 ms a frame)."""
    if not options.enabled:
        return image
    return add_noise(image, draw_noise(image.shape, options.sigma_dn, rng))


class NoiseBank:
    """Pre-drawn noise frames; each call takes a random window of one with a random sign.

    Drawing 400k Gaussians costs about 4 ms, a sixth of the camera budget, so the camera draws
    ``bank_frames`` padded frames once and then picks a random frame, offset (32 x 32 choices)
    and sign per frame: the per-pixel statistics are exact, successive frames are independent
    with probability above 99.9 %.
    """

    PAD = 32

    def __init__(self, shape: tuple[int, ...], options: NoiseOptions, rng: np.random.Generator):
        self.shape = tuple(shape)
        padded = (options.bank_frames, shape[0] + self.PAD, shape[1] + self.PAD) + tuple(shape[2:])
        self._bank = draw_noise(padded, options.sigma_dn, rng)

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        k, dy, dx, sign = rng.integers([0, 0, 0, 0], [len(self._bank), self.PAD, self.PAD, 2])
        window = self._bank[k, dy:dy + self.shape[0], dx:dx + self.shape[1]]
        return window if sign else -window


# --- black border ------------------------------------------------------------------------------



def border_mask(shape: tuple[int, ...], options: BorderOptions) -> np.ndarray:
    """(H, W) bool, True where the sensor images the scene (inside the border)."""
    height, width = shape[:2]
    if not options.enabled:
        return np.ones((height, width), bool)
    x0 = round(options.left_frac * width)
    x1 = width - round(options.right_frac * width)
    y0 = round(options.top_frac * height)
    y1 = height - round(options.bottom_frac * height)
    cols = np.arange(width)[None, :] + 0.5
    rows = np.arange(height)[:, None] + 0.5
    mask = (cols >= x0) & (cols <= x1) & (rows >= y0) & (rows <= y1)
    radius = options.corner_radius_frac * height
    if radius > 0:
        # distance outside the rectangle shrunk by the radius must stay within the radius
        dx = np.maximum(np.maximum(x0 + radius - cols, cols - (x1 - radius)), 0.0)
        dy = np.maximum(np.maximum(y0 + radius - rows, rows - (y1 - radius)), 0.0)
        mask &= dx * dx + dy * dy <= radius * radius
    return mask


def apply_border(image: np.ndarray, mask: np.ndarray, black_dn: int = 0) -> np.ndarray:
    """Set the pixels outside ``mask`` to ``black_dn``."""
    out = image.copy()
    out[~mask] = black_dn
    return out


# --- motor interference ------------------------------------------------------------------------



@dataclass(frozen=True)
class InterferenceReport:
    bars: int = 0
    shift_rows: int = 0
    darkness: float = 0.0

    @property
    def active(self) -> bool:
        return self.bars > 0 or self.shift_rows != 0


def shift_rows(image: np.ndarray, rows: int, fill: int = 0) -> np.ndarray:
    """Move the image down by ``rows`` (up if negative), filling with ``fill``."""
    if rows == 0:
        return image
    out = np.full_like(image, fill)
    if rows > 0:
        out[rows:] = image[:-rows]
    else:
        out[:rows] = image[-rows:]
    return out


def apply_interference(image: np.ndarray, thrust_frac: float, options: InterferenceOptions,
                       rng: np.random.Generator) -> tuple[np.ndarray, InterferenceReport]:
    """Dark flickering bars and a vertical jump that grow with thrust; none with the regulator."""
    thrust = float(np.clip(thrust_frac, 0.0, 1.0))
    if options.regulator or thrust < options.min_thrust_frac:
        return image, InterferenceReport()
    height = image.shape[0]
    n_bars = int(rng.poisson(options.bars_at_full_thrust * thrust))
    jump = int(np.rint(rng.normal(0.0, options.shift_rows_at_full_thrust * thrust)))
    out = shift_rows(image, int(np.clip(jump, -height + 1, height - 1)))
    if out is image:
        out = image.copy()
    lo, hi = options.bar_height_rows
    darkness_sum = 0.0
    for _ in range(n_bars):
        bar = int(rng.integers(lo, hi + 1))
        top = int(rng.integers(-bar + 1, height))
        darkness = options.darkness_at_full_thrust * thrust * float(rng.uniform(0.5, 1.0))
        rows = slice(max(top, 0), min(top + bar, height))
        out[rows] = (out[rows] * (1.0 - darkness)).astype(np.uint8)
        darkness_sum += darkness
    mean_darkness = darkness_sum / n_bars if n_bars else 0.0
    return out, InterferenceReport(bars=n_bars, shift_rows=jump, darkness=mean_darkness)


# --- timing ------------------------------------------------------------------------------------

def draw_capture_lag(mean_s: float, std_s: float, min_s: float, rng: np.random.Generator) -> float:
    """Video input lag (thesis Table 7.3: 21 +/- 11 ms), clipped below at ``min_s``."""
    return max(float(rng.normal(mean_s, std_s)), min_s)
