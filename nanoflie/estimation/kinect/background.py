"""Static background depth: the per-pixel minimum over a ring buffer of frames (thesis eq. 6.1).

Invalid depth (NaN, inf, 0 or negative) reads as ``invalid_depth_m``, a distance beyond any
valid reading, so a pixel that returns depth in any buffered frame takes that depth, and a pixel
that never does stays "far" (anything valid in front of it is foreground).
"""

from __future__ import annotations

import numpy as np

from nanoflie.core.errors import FrameError
from nanoflie.estimation.kinect.options import BackgroundOptions


def sanitize_depth(depth_m: np.ndarray, invalid_depth_m: float) -> np.ndarray:
    """float32 copy of ``depth_m`` with NaN, inf and values <= 0 replaced by ``invalid_depth_m``."""
    z = np.array(depth_m, dtype=np.float32, copy=True)
    bad = ~np.isfinite(z)
    bad |= z <= 0.0
    z[bad] = np.float32(invalid_depth_m)
    return z


class BackgroundModel:
    """Per-pixel minimum depth over the last ``n_frames`` frames.

    ``add(depth)`` pushes a frame (the oldest drops out once the buffer is full); ``background``
    is the minimum, recomputed lazily. ``ready`` is true once the buffer is full.
    """

    def __init__(self, opts: BackgroundOptions | None = None) -> None:
        self.opts = opts or BackgroundOptions()
        self._buf: np.ndarray | None = None
        self._count = 0
        self._next = 0
        self._min: np.ndarray | None = None

    @property
    def ready(self) -> bool:
        return self._count >= self.opts.n_frames

    @property
    def count(self) -> int:
        return self._count

    def reset(self) -> None:
        self._buf = None
        self._count = 0
        self._next = 0
        self._min = None

    def add(self, depth_m: np.ndarray) -> None:
        z = sanitize_depth(depth_m, self.opts.invalid_depth_m)
        if z.ndim != 2:
            raise FrameError(f"background depth must be a 2-D image, got shape {z.shape}")
        if self._buf is None:
            self._buf = np.empty((self.opts.n_frames, *z.shape), np.float32)
        elif self._buf.shape[1:] != z.shape:
            raise FrameError(f"depth shape {z.shape} differs from the background's "
                             f"{self._buf.shape[1:]}; call reset() after changing the sensor")
        self._buf[self._next] = z
        self._next = (self._next + 1) % self.opts.n_frames
        self._count = min(self._count + 1, self.opts.n_frames)
        self._min = None

    @property
    def background(self) -> np.ndarray:
        """(H, W) float32 background depth in metres; no NaN (invalid reads invalid_depth_m)."""
        if self._buf is None:
            raise FrameError("the background is empty: add() depth frames first")
        if self._min is None:
            self._min = self._buf[: self._count].min(axis=0)
        return self._min
