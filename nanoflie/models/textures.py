"""Procedural, deterministic textures for the rooms and the vehicles.

The monocular SLAM front end needs many FAST corners in every part of the view, so every
surface gets a natural-looking, non-repeating texture with high-contrast detail: multi-octave
value noise (concrete, plaster, wood grain, carpet fibres) plus random shapes with sharp corners
(tape marks, stains, paper, letter-like strokes). Everything is drawn from a
``numpy.random.Generator`` seeded from the texture recipe, so the same recipe gives the same
bytes on every machine and every call.

Textures are encoded as PNG (``cv2.imencode``) and cached in-process, so a second world build
costs nothing here.
"""

from __future__ import annotations

import dataclasses
import functools
import zlib
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

Kind = Literal["concrete", "carpet", "plaster", "wood", "poster", "ceiling", "cardboard"]
KINDS: tuple[str, ...] = ("concrete", "carpet", "plaster", "wood", "poster", "ceiling", "cardboard")


@dataclass(frozen=True)
class TextureRecipe:
    """What to draw: a kind, a size in pixels, a seed and a base colour (RGB, 0..255)."""

    kind: Kind
    width_px: int
    height_px: int
    seed: int
    base_rgb: tuple[int, int, int] = (128, 128, 128)
    shapes_per_mpx: float = 800.0
    """Density of random shapes (per million pixels)."""
    png_compression: int = 1
    """zlib level for the PNG (1 = fast to encode and decode)."""

    def file_stem(self) -> str:
        """A short unique name for the asset, stable across processes."""
        key = repr(dataclasses.astuple(self)).encode()
        return f"{self.kind}_{zlib.crc32(key):08x}"


def value_noise(
    rng: np.random.Generator, shape: tuple[int, int], cell_px: float, octaves: int = 5,
    persistence: float = 0.55,
) -> np.ndarray:
    """Multi-octave value noise in [0, 1], float32, of the given (rows, cols) shape.

    Octave k uses random values on a grid of ``cell_px / 2**k`` pixels, upsampled bicubically.
    """
    rows, cols = shape
    out = np.zeros(shape, np.float32)
    amp, total = 1.0, 0.0
    cell = float(cell_px)
    for _ in range(octaves):
        gr = max(2, int(np.ceil(rows / cell)) + 2)
        gc = max(2, int(np.ceil(cols / cell)) + 2)
        grid = rng.random((gr, gc), dtype=np.float32)
        up = cv2.resize(grid, (int(gc * cell), int(gr * cell)), interpolation=cv2.INTER_CUBIC)
        out += amp * up[:rows, :cols]
        total += amp
        amp *= persistence
        cell = max(1.0, cell / 2.0)
    out /= total
    lo, hi = np.percentile(out, (1.0, 99.0))
    return np.clip((out - lo) / max(hi - lo, 1e-6), 0.0, 1.0)


def _tint(gray: np.ndarray, base_rgb: tuple[int, int, int], contrast: float) -> np.ndarray:
    """Colour a [0,1] field around a base colour; returns float32 RGB in 0..255."""
    base = np.asarray(base_rgb, np.float32)
    g = (gray - 0.5)[..., None] * contrast
    return np.clip(base[None, None, :] * (1.0 + g), 0.0, 255.0)


def _random_colour(
    rng: np.random.Generator, base_rgb: tuple[int, int, int], spread: float
) -> tuple[float, ...]:
    base = np.asarray(base_rgb, np.float64)
    if rng.random() < 0.5:  # dark or light relative to the base: high contrast
        c = base * rng.uniform(0.15, 0.45)
    else:
        c = base + (255.0 - base) * rng.uniform(0.5, 0.95)
    c = c + rng.normal(0.0, spread, 3)
    return tuple(float(v) for v in np.clip(c, 0, 255))


def _draw_shapes(
    img: np.ndarray, rng: np.random.Generator, count: int, base_rgb: tuple[int, int, int],
    size_px: tuple[float, float], spread: float = 10.0,
) -> None:
    """Draw ``count`` random polygons, rectangles, ellipses and strokes into ``img`` in place."""
    h, w = img.shape[:2]
    smin, smax = size_px
    for _ in range(count):
        cx, cy = rng.uniform(0, w), rng.uniform(0, h)
        s = float(np.exp(rng.uniform(np.log(smin), np.log(smax))))
        col = _random_colour(rng, base_rgb, spread)
        kind = rng.integers(0, 5)
        if kind == 0:  # rotated rectangle (paper, tape, tile)
            ang = rng.uniform(0, 180)
            box = cv2.boxPoints(((cx, cy), (s, s * rng.uniform(0.2, 1.0)), ang))
            cv2.fillPoly(img, [np.round(box).astype(np.int32)], col, cv2.LINE_AA)
        elif kind == 1:  # triangle / irregular polygon
            n = int(rng.integers(3, 7))
            ang = np.sort(rng.uniform(0, 2 * np.pi, n))
            rad = s * rng.uniform(0.3, 0.7, n)
            pts = np.stack([cx + rad * np.cos(ang), cy + rad * np.sin(ang)], 1)
            cv2.fillPoly(img, [np.round(pts).astype(np.int32)], col, cv2.LINE_AA)
        elif kind == 2:  # ellipse blob
            axes = (max(1, int(s * rng.uniform(0.2, 0.5))), max(1, int(s * rng.uniform(0.1, 0.5))))
            cv2.ellipse(img, (int(cx), int(cy)), axes, rng.uniform(0, 180), 0, 360, col, -1,
                        cv2.LINE_AA)
        else:  # letter-like stroke: a polyline with sharp turns
            n = int(rng.integers(2, 5))
            steps = rng.normal(0.0, s * 0.4, (n, 2))
            pts = np.cumsum(np.vstack([[cx, cy], steps]), 0)
            thick = max(1, int(s * rng.uniform(0.04, 0.12)))
            cv2.polylines(img, [np.round(pts).astype(np.int32)], False, col, thick, cv2.LINE_AA)


def _speckle(img: np.ndarray, rng: np.random.Generator, fraction: float, strength: float) -> None:
    """Salt-and-pepper speckles (carpet fibres, aggregate in concrete), in place."""
    h, w = img.shape[:2]
    n = int(fraction * h * w)
    ys, xs = rng.integers(0, h, n), rng.integers(0, w, n)
    sign = np.where(rng.random(n) < 0.5, -1.0, 1.0).astype(np.float32)
    img[ys, xs] = np.clip(img[ys, xs] + sign[:, None] * strength, 0, 255)


def _base_field(recipe: TextureRecipe, rng: np.random.Generator) -> np.ndarray:
    h, w = recipe.height_px, recipe.width_px
    k = recipe.kind
    if k == "wood":
        n = value_noise(rng, (h, w), 64.0, 4)
        grain = value_noise(rng, (h // 8 + 1, w), 8.0, 3)
        grain = cv2.resize(grain, (w, h), interpolation=cv2.INTER_LINEAR)
        field = 0.5 + 0.5 * np.sin(grain * 40.0 + n * 6.0)
        return _tint(0.6 * field + 0.4 * n, recipe.base_rgb, 0.9)
    if k == "carpet":
        n = value_noise(rng, (h, w), 96.0, 6, 0.7)
        return _tint(n, recipe.base_rgb, 0.8)
    if k == "ceiling":
        n = value_noise(rng, (h, w), 32.0, 4)
        img = _tint(n, recipe.base_rgb, 0.25)
        step = max(8, w // 8)
        for x in range(0, w, step):  # suspended-ceiling grid
            img[:, x:x + 3] *= 0.55
        for y in range(0, h, step):
            img[y:y + 3, :] *= 0.55
        return img
    if k == "poster":
        n = value_noise(rng, (h, w), w / 4.0, 3)
        return _tint(n, recipe.base_rgb, 1.2)
    contrast = {"concrete": 0.8, "plaster": 0.5, "cardboard": 0.5}[k]
    return _tint(value_noise(rng, (h, w), 128.0, 6), recipe.base_rgb, contrast)


def generate_rgb(recipe: TextureRecipe) -> np.ndarray:
    """The texture as a uint8 RGB image of shape (height_px, width_px, 3)."""
    rng = np.random.default_rng(recipe.seed)
    img = np.ascontiguousarray(_base_field(recipe, rng), np.float32)
    h, w = recipe.height_px, recipe.width_px
    count = int(recipe.shapes_per_mpx * h * w / 1e6) + 1
    small = max(4.0, min(h, w) / 200.0)
    if recipe.kind == "poster":
        _draw_shapes(img, rng, count, recipe.base_rgb, (w / 30.0, w / 4.0), spread=90.0)
        cv2.rectangle(img, (0, 0), (w - 1, h - 1), (250, 250, 250), max(2, w // 40))
    else:
        _draw_shapes(img, rng, count, recipe.base_rgb, (small, small * 12.0))
    speckle = {"carpet": 0.04, "concrete": 0.01, "plaster": 0.004, "cardboard": 0.004}
    if recipe.kind in speckle:
        _speckle(img, rng, speckle[recipe.kind], 70.0)
    return np.clip(img, 0, 255).astype(np.uint8)


@functools.lru_cache(maxsize=64)
def texture_png(recipe: TextureRecipe) -> bytes:
    """PNG bytes of the texture (cached per process; deterministic)."""
    rgb = generate_rgb(recipe)
    ok, buf = cv2.imencode(
        ".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR),
        [cv2.IMWRITE_PNG_COMPRESSION, recipe.png_compression],
    )
    if not ok:
        raise RuntimeError(f"cv2.imencode failed for texture {recipe}")
    return buf.tobytes()
