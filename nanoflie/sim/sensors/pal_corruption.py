"""Transmission corruption of the 5.8 GHz analog link (thesis sec. 6.6.2, fig. 3.17c, 6.11).

Up to 20 % of frames were unusable late in a battery. The kinds:

* ``row_shift``: a band of rows (down to the bottom of the frame) shifted sideways by a pixel
  clock / sync error; 1 us is about 13.5 px (52 us active line sampled to 720 px);
* ``vertical_shift``: the whole frame shifted several rows up or down;
* ``contrast``: gain and offset artefacts that lift the black border;
* ``snow``: bands of strong noise;
* ``lost_rows``: the digitiser's blue from some row to the bottom (signal lost mid-frame);
* ``blue``: a whole blue frame (lost signal).

:func:`draw_corruption` decides whether and how to corrupt a frame and returns a
:class:`Corruption` record; :func:`apply_corruption` applies it. The record is ground truth
for the SLAM's corrupt-frame detector.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nanoflie.sim.sensors.options import KINDS, CorruptionOptions

BLUE_RGB = (0, 0, 255)
BLUE_GREY = 29  # BT.601 luma of pure blue: 0.114 * 255




@dataclass(frozen=True)
class Corruption:
    """What was done to a frame. ``kind`` is "none" for a clean frame."""

    kind: str = "none"
    row0: int = 0  # first affected row
    row1: int = 0  # one past the last affected row
    shift_px: int = 0  # horizontal (row_shift) or vertical (vertical_shift) shift
    gain: float = 1.0
    offset_dn: float = 0.0
    seed: int = 0  # for the snow pattern

    @property
    def corrupt(self) -> bool:
        return self.kind != "none"


def corruption_rate(options: CorruptionOptions, vbat_v: float) -> float:
    if not options.enabled:
        return 0.0
    drop = max(options.vbat_nominal_v - vbat_v, 0.0)
    return float(np.clip(options.rate + options.rate_per_volt * drop, 0.0, options.rate_max))


def draw_corruption(height: int, options: CorruptionOptions, vbat_v: float,
                    rng: np.random.Generator) -> Corruption:
    """Decide whether a frame of ``height`` rows is corrupted, and how."""
    if rng.random() >= corruption_rate(options, vbat_v):
        return Corruption()
    weights = np.asarray(options.weights)
    kind = KINDS[int(rng.choice(len(KINDS), p=weights / weights.sum()))]
    row0 = int(rng.integers(0, height * 3 // 4))
    if kind == "row_shift":
        sync_us = rng.uniform(*options.sync_error_us) * rng.choice([-1.0, 1.0])
        return Corruption(kind, row0, height, int(np.rint(sync_us * options.px_per_us)))
    if kind == "vertical_shift":
        lo, hi = options.vertical_shift_rows
        shift = int(rng.integers(lo, hi + 1)) * int(rng.choice([-1, 1]))
        return Corruption(kind, 0, height, shift)
    if kind == "contrast":
        row1 = int(rng.integers(row0 + 1, height + 1))
        if rng.random() < 0.5:
            row0, row1 = 0, height
        gain = float(rng.choice([rng.uniform(0.3, 0.6), rng.uniform(1.5, 3.0)]))
        return Corruption(kind, row0, row1, gain=gain, offset_dn=float(rng.uniform(30.0, 90.0)))
    if kind == "snow":
        row1 = int(min(height, row0 + rng.integers(8, height // 3)))
        return Corruption(kind, row0, row1, gain=float(rng.uniform(0.5, 1.0)),
                          seed=int(rng.integers(2**31)))
    if kind == "lost_rows":
        return Corruption(kind, max(row0, height // 4), height)
    return Corruption("blue", 0, height)


def apply_corruption(image: np.ndarray, corruption: Corruption) -> np.ndarray:
    """Apply ``corruption`` to a uint8 frame (grey or RGB); returns a new array if it changes."""
    kind = corruption.kind
    if kind == "none":
        return image
    out = image.copy()
    rows = slice(corruption.row0, corruption.row1)
    if kind == "row_shift":
        band = image[rows]
        shift = corruption.shift_px
        out[rows] = 0
        if shift > 0:
            out[rows, shift:] = band[:, :-shift]
        elif shift < 0:
            out[rows, :shift] = band[:, -shift:]
    elif kind == "vertical_shift":
        shift = corruption.shift_px
        out[:] = 0
        if shift > 0:
            out[shift:] = image[:-shift]
        elif shift < 0:
            out[:shift] = image[-shift:]
    elif kind == "contrast":
        band = image[rows].astype(np.float32) * corruption.gain + corruption.offset_dn
        out[rows] = np.clip(band, 0, 255).astype(np.uint8)
    elif kind == "snow":
        snow_rng = np.random.default_rng(corruption.seed)
        band = image[rows].astype(np.float32)
        snow = snow_rng.integers(0, 256, band.shape[:2], dtype=np.uint8).astype(np.float32)
        if band.ndim == 3:
            snow = snow[..., None]
        mix = corruption.gain
        out[rows] = np.clip((1.0 - mix) * band + mix * snow, 0, 255).astype(np.uint8)
    elif kind in ("lost_rows", "blue"):
        out[rows] = BLUE_RGB if out.ndim == 3 else BLUE_GREY
    else:
        allowed = ", ".join(("none",) + KINDS)
        raise ValueError(f"unknown corruption kind {kind!r}; allowed: {allowed}")
    return out
