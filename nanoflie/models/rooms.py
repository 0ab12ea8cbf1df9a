"""Rooms as MJCF models: a motion-capture lab and an office, with procedural textures.

World frame: Z up, origin at the centre of the floor. Everything in a room is static and sits
directly in the worldbody (MuJoCo never collides static geoms with each other). Floor, walls
and furniture collide (contype = conaffinity = 1); posters, cameras on the walls and other
decoration are visual only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from dm_control import mjcf

from nanoflie.models import furniture as fu
from nanoflie.models.furniture import Box
from nanoflie.models.textures import TextureRecipe, texture_png

ROOMS: tuple[str, ...] = ("mocap_lab", "office")
WALLS: tuple[str, ...] = ("xpos", "xneg", "ypos", "yneg")


@dataclass(frozen=True)
class RoomSpec:
    """A rectangular room: interior size, textures, furniture, decoration and lights."""

    name: str
    size_m: tuple[float, float, float]
    """Interior length (x), width (y) and height (z)."""
    floor_kind: str
    floor_rgb: tuple[int, int, int]
    wall_rgb: tuple[int, int, int]
    pieces: tuple[Box, ...]
    lights: tuple[tuple[float, float, float], ...]
    seed: int
    px_per_m: float = 256.0
    max_px: int = 2048
    wall_thickness_m: float = 0.1
    flight_margin_m: float = 0.1
    """Free flight space = interior shrunk by this margin (walls and ceiling)."""
    floor_friction: float = 1.0


def _poster(name: str, wall: str, size: tuple[float, float, float], u: float, z: float,
            w: float, h: float, material: str) -> Box:
    """A thin, visual-only poster on a wall; ``u`` runs along the wall (x or y)."""
    lx, ly, _ = size
    t = 0.003
    if wall in ("xpos", "xneg"):
        sgn = 1.0 if wall == "xpos" else -1.0
        return Box(name, (sgn * (0.5 * lx - t), u, z), (t, 0.5 * w, 0.5 * h), material,
                   collide=False)
    sgn = 1.0 if wall == "ypos" else -1.0
    return Box(name, (u, sgn * (0.5 * ly - t), z), (0.5 * w, t, 0.5 * h), material, collide=False)


def _posters(size, count: int, seed: int, z_range=(1.0, 2.3)) -> tuple[Box, ...]:
    """``count`` posters spread over the four walls (deterministic from ``seed``)."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(count):
        wall = WALLS[k % 4]
        span = size[1] if wall in ("xpos", "xneg") else size[0]
        w, h = float(rng.uniform(0.45, 1.0)), float(rng.uniform(0.5, 1.1))
        slot = (k // 4 + 0.5 + rng.uniform(-0.2, 0.2)) / max(1, (count + 3) // 4)
        u = -0.5 * span + 0.4 + slot * (span - 0.8)
        z = float(rng.uniform(z_range[0] + 0.5 * h, z_range[1] - 0.5 * h + 0.4))
        out.append(_poster(f"poster{k}", wall, size, u, z, w, h, f"poster{k % 8}"))
    return tuple(out)


def _mocap_lab() -> RoomSpec:
    size = (8.0, 6.0, 3.5)
    lx, ly, lz = size
    cams: list[Box] = []
    for k, (x, y) in enumerate(((-3.9, -2.9), (0.0, -2.9), (3.9, -2.9), (3.9, 0.0), (3.9, 2.9),
                                (0.0, 2.9), (-3.9, 2.9), (-3.9, 0.0))):
        cams.extend(fu.mocap_camera(f"mocap{k}", (x * 0.98, y * 0.97, 3.05)))
    pieces = (
        *fu.table("table0", 3.3, -1.6, 90.0),
        *fu.table("table1", -3.3, 1.4, 90.0, length=1.8),
        *fu.monitor("screen0", 3.35, -1.6, 180.0, 0.74),
        *fu.crate("crate0", -3.5, -2.5, 10.0, (0.3, 0.25, 0.25)),
        *fu.crate("crate1", -3.45, -2.45, 35.0, (0.2, 0.18, 0.15), z0=0.5),
        *fu.crate("crate2", 3.4, 2.4, -15.0, (0.35, 0.3, 0.4)),
        *fu.crate("crate3", 2.6, 2.6, 20.0, (0.25, 0.25, 0.2)),
        *fu.crate("crate4", -1.5, 2.7, 0.0, (0.6, 0.2, 0.45), material="metal"),
        *fu.chair("chair0", 2.7, -1.5, 180.0),
        *fu.shelf("shelf0", 0.8, 2.8, -90.0, width=1.2, seed=3),
        *cams,
        Box("door", (-2.2, 0.5 * ly - 0.02, 1.02), (0.45, 0.02, 1.02), "door"),
        Box("door_handle", (-1.9, 0.5 * ly - 0.05, 1.0), (0.06, 0.015, 0.012), "metal",
            collide=False),
        Box("whiteboard", (0.5 * lx - 0.01, 0.3, 1.5), (0.01, 0.9, 0.6), "whiteboard",
            collide=False),
        Box("mat", (0.0, 0.0, 0.0006), (0.6, 0.6, 0.0005), "cardboard", collide=False),
        *_posters(size, 12, seed=11),
    )
    lights = ((-2.0, -1.5, lz - 0.1), (2.0, 1.5, lz - 0.1), (2.0, -1.5, lz - 0.1),
              (-2.0, 1.5, lz - 0.1))
    return RoomSpec("mocap_lab", size, "concrete", (135, 135, 130), (205, 200, 190), pieces,
                    lights, seed=100)


def _office() -> RoomSpec:
    size = (5.0, 4.0, 2.7)
    lx, ly, lz = size
    wx = 0.5 * lx - 0.03
    window = (
        Box("window_glass", (wx, -0.6, 1.5), (0.01, 0.8, 0.55), "glass", collide=False),
        Box("window_top", (wx - 0.02, -0.6, 2.06), (0.03, 0.84, 0.04), "frame"),
        Box("window_bottom", (wx - 0.02, -0.6, 0.94), (0.03, 0.84, 0.04), "frame"),
        Box("window_left", (wx - 0.02, 0.22, 1.5), (0.03, 0.04, 0.6), "frame"),
        Box("window_right", (wx - 0.02, -1.42, 1.5), (0.03, 0.04, 0.6), "frame"),
        Box("window_mid", (wx - 0.02, -0.6, 1.5), (0.025, 0.02, 0.55), "frame"),
    )
    pieces = (
        *fu.table("desk0", -1.95, -1.2, 90.0, length=1.4, depth=0.7),
        *fu.table("desk1", 1.2, -1.6, 0.0, length=1.4, depth=0.7),
        *fu.monitor("screen0", -2.05, -1.2, 0.0, 0.74),
        *fu.monitor("screen1", 1.2, -1.7, 90.0, 0.74),
        *fu.chair("chair0", -1.35, -1.1, 0.0),
        *fu.chair("chair1", 1.0, -1.0, 100.0),
        *fu.shelf("shelf0", -2.3, 1.0, 0.0, width=1.0, seed=5),
        *fu.shelf("shelf1", 0.4, 1.8, -90.0, width=1.2, height=1.6, levels=4, seed=6),
        *fu.crate("cabinet0", 2.2, 1.6, 0.0, (0.25, 0.3, 0.5), material="metal"),
        *fu.crate("bin0", 2.0, -0.3, 0.0, (0.12, 0.12, 0.18), material="book_b"),
        *window,
        Box("door", (-1.0, -0.5 * ly + 0.02, 1.02), (0.45, 0.02, 1.02), "door"),
        Box("door_handle", (-0.7, -0.5 * ly + 0.05, 1.0), (0.06, 0.015, 0.012), "metal",
            collide=False),
        Box("rug", (0.3, 0.2, 0.0006), (1.0, 0.7, 0.0005), "fabric", collide=False),
        *_posters(size, 9, seed=21, z_range=(1.0, 2.0)),
    )
    lights = ((-1.2, 0.0, lz - 0.1), (1.2, 0.0, lz - 0.1))
    return RoomSpec("office", size, "carpet", (95, 85, 110), (225, 220, 205), pieces, lights,
                    seed=200, px_per_m=320.0)


ROOM_SPECS: dict[str, RoomSpec] = {"mocap_lab": _mocap_lab(), "office": _office()}


def room_spec(name: str) -> RoomSpec:
    """The spec of a room; raises ValueError listing the allowed names."""
    try:
        return ROOM_SPECS[name]
    except KeyError:
        raise ValueError(f"unknown room {name!r}; choose one of {', '.join(ROOMS)}") from None


def room_bounds(name: str) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) corners of the free flight space in world coordinates (metres).

    The interior shrunk by the flight margin at the walls and the ceiling; the floor (z = 0) is
    the lower bound. A vehicle outside this box has left the room.
    """
    spec = room_spec(name)
    lx, ly, lz = spec.size_m
    m = spec.flight_margin_m
    lo = np.array([-0.5 * lx + m, -0.5 * ly + m, 0.0])
    hi = np.array([0.5 * lx - m, 0.5 * ly - m, lz - m])
    return lo, hi


def _px(spec: RoomSpec, metres: float) -> int:
    return int(min(spec.max_px, max(64, round(metres * spec.px_per_m / 16) * 16)))


def _surface_recipes(spec: RoomSpec) -> dict[str, TextureRecipe]:
    lx, ly, lz = spec.size_m
    s = spec.seed
    rec = {
        "floor": TextureRecipe(spec.floor_kind, _px(spec, lx), _px(spec, ly), s, spec.floor_rgb),
        "ceiling": TextureRecipe("ceiling", _px(spec, lx) // 2, _px(spec, ly) // 2, s + 1,
                                 (215, 215, 210)),
    }
    for k, wall in enumerate(WALLS):
        span = ly if wall in ("xpos", "xneg") else lx
        rec[f"wall_{wall}"] = TextureRecipe("plaster", _px(spec, span), _px(spec, lz), s + 2 + k,
                                            spec.wall_rgb)
    rec.update({
        "wood": TextureRecipe("wood", 512, 512, s + 10, (150, 105, 65)),
        "door": TextureRecipe("wood", 256, 512, s + 11, (120, 80, 50)),
        "cardboard": TextureRecipe("cardboard", 512, 512, s + 12, (175, 135, 90)),
        "fabric": TextureRecipe("carpet", 256, 256, s + 13, (60, 70, 95)),
        "metal": TextureRecipe("plaster", 256, 256, s + 14, (120, 125, 130)),
        "whiteboard": TextureRecipe("poster", 512, 384, s + 15, (235, 235, 235),
                                    shapes_per_mpx=120.0),
    })
    rng = np.random.default_rng(s + 50)
    for k in range(8):
        rgb = tuple(int(v) for v in rng.integers(60, 230, 3))
        rec[f"poster{k}"] = TextureRecipe("poster", 384, 512, s + 20 + k, rgb,
                                          shapes_per_mpx=250.0)
    return rec


PLAIN_MATERIALS: dict[str, dict] = {
    "book_a": {"rgba": (0.55, 0.1, 0.1, 1)},
    "book_b": {"rgba": (0.1, 0.25, 0.5, 1)},
    "book_c": {"rgba": (0.85, 0.75, 0.3, 1)},
    "screen": {"rgba": (0.03, 0.05, 0.08, 1), "specular": 0.8},
    "camera_body": {"rgba": (0.05, 0.05, 0.05, 1)},
    "strobe": {"rgba": (0.9, 0.1, 0.1, 1), "emission": 0.8},
    "glass": {"rgba": (0.7, 0.85, 1.0, 1), "emission": 0.6},
    "frame": {"rgba": (0.95, 0.95, 0.95, 1)},
}


def _add_materials(root: mjcf.RootElement, spec: RoomSpec) -> None:
    for name, recipe in _surface_recipes(spec).items():
        tex = root.asset.add(
            "texture", name=name, type="2d",
            file=mjcf.Asset(contents=texture_png(recipe), extension=".png"),
        )
        root.asset.add("material", name=name, texture=tex, texrepeat=(1, 1), texuniform=False,
                       specular=0.1, shininess=0.1)
    for name, attrs in PLAIN_MATERIALS.items():
        root.asset.add("material", name=name, **attrs)


def _add_box(root: mjcf.RootElement, box: Box) -> None:
    coll = {"contype": 1, "conaffinity": 1} if box.collide else {"contype": 0, "conaffinity": 0}
    root.worldbody.add(
        "geom", name=box.name, type="box", pos=box.pos, size=box.half,
        euler=(0.0, 0.0, box.yaw_deg), material=box.material, group=0, **coll,
    )


def _add_shell(root: mjcf.RootElement, spec: RoomSpec) -> None:
    lx, ly, lz = spec.size_m
    t = spec.wall_thickness_m
    fr = (spec.floor_friction, 0.005, 0.0001)
    root.worldbody.add("geom", name="floor", type="plane", size=(0.5 * lx, 0.5 * ly, 0.1),
                       material="floor", friction=fr, contype=1, conaffinity=1)
    root.worldbody.add("geom", name="ceiling", type="box", pos=(0, 0, lz + 0.5 * t),
                       size=(0.5 * lx, 0.5 * ly, 0.5 * t), material="ceiling")
    # Walls: the texture is mapped on the inner face (the one facing the room centre).
    walls = {
        "xpos": ((0.5 * (lx + t), 0, 0.5 * lz), (0.5 * t, 0.5 * ly + t, 0.5 * lz)),
        "xneg": ((-0.5 * (lx + t), 0, 0.5 * lz), (0.5 * t, 0.5 * ly + t, 0.5 * lz)),
        "ypos": ((0, 0.5 * (ly + t), 0.5 * lz), (0.5 * lx + t, 0.5 * t, 0.5 * lz)),
        "yneg": ((0, -0.5 * (ly + t), 0.5 * lz), (0.5 * lx + t, 0.5 * t, 0.5 * lz)),
    }
    for wall, (pos, half) in walls.items():
        root.worldbody.add("geom", name=f"wall_{wall}", type="box", pos=pos, size=half,
                           material=f"wall_{wall}", contype=1, conaffinity=1)


def _add_lights(root: mjcf.RootElement, spec: RoomSpec) -> None:
    root.visual.headlight.set_attributes(ambient=(0.35, 0.35, 0.35), diffuse=(0.25, 0.25, 0.25),
                                         specular=(0.0, 0.0, 0.0))
    for k, p in enumerate(spec.lights):
        root.worldbody.add("light", name=f"light{k}", pos=p, dir=(0, 0, -1), directional=False,
                           castshadow=False, diffuse=(0.45, 0.45, 0.42), specular=(0.05,) * 3,
                           attenuation=(1.0, 0.0, 0.0), cutoff=80.0, exponent=1.0)


def build_room(name: str) -> mjcf.RootElement:
    """The MJCF model of room ``name`` (one of ``ROOMS``), model name = the room name."""
    spec = room_spec(name)
    root = mjcf.RootElement(model=spec.name)
    _add_materials(root, spec)
    _add_shell(root, spec)
    for box in spec.pieces:
        _add_box(root, box)
    _add_lights(root, spec)
    return root
