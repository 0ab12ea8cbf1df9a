"""Furniture as lists of static boxes: tables, desks, chairs, shelves, crates, mocap cameras.

Every piece is a tuple of :class:`Box` es in world coordinates (metres, Z up), so rooms are plain
data and the MJCF builder only has one kind of thing to place.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Box:
    """One static box: centre, half sizes, yaw about Z, material name, whether it collides."""

    name: str
    pos: tuple[float, float, float]
    half: tuple[float, float, float]
    material: str
    yaw_deg: float = 0.0
    collide: bool = True


def _rot(yaw_deg: float, dx: float, dy: float) -> tuple[float, float]:
    a = np.deg2rad(yaw_deg)
    return (float(np.cos(a) * dx - np.sin(a) * dy), float(np.sin(a) * dx + np.cos(a) * dy))


def _local(name: str, x: float, y: float, yaw: float, parts, material: str) -> tuple[Box, ...]:
    """Place parts given as (suffix, (dx, dy, z), half[, material]) in a frame at (x, y, yaw)."""
    out = []
    for part in parts:
        suffix, (dx, dy, z), half = part[:3]
        mat = part[3] if len(part) > 3 else material
        ox, oy = _rot(yaw, dx, dy)
        out.append(Box(f"{name}_{suffix}", (x + ox, y + oy, z), half, mat, yaw))
    return tuple(out)


def table(name: str, x: float, y: float, yaw: float, length: float = 1.6, depth: float = 0.8,
          height: float = 0.74, material: str = "wood") -> tuple[Box, ...]:
    """A table: top and four legs."""
    lx, ly, t, leg = 0.5 * length, 0.5 * depth, 0.02, 0.025
    hl = 0.5 * (height - 2 * t)
    parts = [("top", (0, 0, height - t), (lx, ly, t))]
    for k, (sx, sy) in enumerate(((1, 1), (1, -1), (-1, 1), (-1, -1))):
        parts.append((f"leg{k}", (sx * (lx - 0.05), sy * (ly - 0.05), hl), (leg, leg, hl), "metal"))
    return _local(name, x, y, yaw, parts, material)


def chair(name: str, x: float, y: float, yaw: float, material: str = "fabric") -> tuple[Box, ...]:
    """An office chair as boxes: seat, back, column and base (the back is at local -x)."""
    parts = [
        ("seat", (0, 0, 0.46), (0.23, 0.23, 0.04)),
        ("back", (-0.21, 0, 0.78), (0.03, 0.21, 0.26)),
        ("column", (0, 0, 0.22), (0.03, 0.03, 0.2), "metal"),
        ("base", (0, 0, 0.03), (0.28, 0.04, 0.03), "metal"),
        ("base2", (0, 0, 0.03), (0.04, 0.28, 0.03), "metal"),
    ]
    return _local(name, x, y, yaw, parts, material)


def shelf(name: str, x: float, y: float, yaw: float, width: float = 1.0, depth: float = 0.35,
          height: float = 1.9, levels: int = 5, seed: int = 0) -> tuple[Box, ...]:
    """A bookshelf (open side at local +x) with sides, shelves and rows of books / boxes."""
    rng = np.random.default_rng(seed)
    w, d, t = 0.5 * width, 0.5 * depth, 0.012
    parts: list = [
        ("side0", (0, w - t, 0.5 * height), (d, t, 0.5 * height)),
        ("side1", (0, -w + t, 0.5 * height), (d, t, 0.5 * height)),
        ("back", (-d + t, 0, 0.5 * height), (t, w, 0.5 * height)),
    ]
    dz = height / levels
    for k in range(levels + 1):
        parts.append((f"board{k}", (0, 0, min(k * dz + t, height - t)), (d, w, t)))
        if k == levels:
            break
        yy = -w + 2 * t
        n = 0
        while yy < w - 0.08:
            bw = float(rng.uniform(0.03, 0.09))
            bh = float(rng.uniform(0.45, 0.85)) * (dz - 2 * t)
            mat = ("book_a", "book_b", "book_c", "cardboard")[int(rng.integers(0, 4))]
            parts.append((f"item{k}_{n}", (0.0, yy + bw, k * dz + 2 * t + 0.5 * bh),
                          (0.8 * d, bw, 0.5 * bh), mat))
            yy += 2 * bw + float(rng.uniform(0.005, 0.06))
            n += 1
    return _local(name, x, y, yaw, parts, "wood")


def crate(name: str, x: float, y: float, yaw: float, half: tuple[float, float, float],
          material: str = "cardboard", z0: float = 0.0) -> tuple[Box, ...]:
    """A box standing on the floor (or on ``z0``)."""
    return (Box(name, (x, y, z0 + half[2]), half, material, yaw),)


def monitor(name: str, x: float, y: float, yaw: float, z0: float) -> tuple[Box, ...]:
    """A computer screen on a foot, facing local +x."""
    parts = [
        ("foot", (0, 0, z0 + 0.01), (0.1, 0.12, 0.01), "metal"),
        ("stem", (-0.03, 0, z0 + 0.15), (0.015, 0.02, 0.14), "metal"),
        ("screen", (0, 0, z0 + 0.35), (0.015, 0.3, 0.18), "screen"),
    ]
    return _local(name, x, y, yaw, parts, "metal")


def mocap_camera(
    name: str, p: tuple[float, float, float], target=(0.0, 0.0, 1.0)
) -> tuple[Box, ...]:
    """A motion-capture camera on a wall bracket, yawed towards the target (visual only)."""
    yaw = float(np.rad2deg(np.arctan2(target[1] - p[1], target[0] - p[0])))
    ox, oy = _rot(yaw, 0.09, 0.0)
    return (
        Box(f"{name}_housing", p, (0.07, 0.05, 0.045), "camera_body", yaw, collide=False),
        Box(f"{name}_ring", (p[0] + ox, p[1] + oy, p[2]), (0.02, 0.045, 0.04), "strobe", yaw,
            collide=False),
        Box(f"{name}_bracket", (p[0] - 1.5 * ox, p[1] - 1.5 * oy, p[2] + 0.06),
            (0.08, 0.015, 0.015), "metal", yaw, collide=False),
    )
