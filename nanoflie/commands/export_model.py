"""Write a vehicle or a world as a standalone MJCF file with its assets, for plain MuJoCo.

``nanoflie export-model NAME --out DIR`` writes ``DIR/NAME.xml`` (and the textures a room uses).
NAME is a vehicle (``crazyflie1_camera``, ``crazyflie21``) or a room (``mocap_lab``, ``office``).

- A vehicle comes on a free joint over a plain floor, with a light, standing on its legs; the
  keyframe ``hover`` holds it at 1 m with each rotor at a quarter of its weight.
- A room comes with the vehicle of ``--vehicle`` standing at the origin, as nanoflie flies it.

Everything the model needs is in the XML: the free joint ``cf/`` carrying ``cf/base`` (explicit
mass and inertia), thrust actuators ``cf/thrust1..4`` (ctrl = N along the rotor axis, the
rotor's reaction torque as the yaw gear), sensors ``cf/gyro`` and ``cf/accel`` at site
``cf/imu``, and the onboard camera ``cf/pal``. ``--motor-lag-s`` adds nanoflie's first-order
motor lag as actuator dynamics (off by default: ctrl acts at once). Load it with
``mujoco.MjModel.from_xml_path(DIR/NAME.xml)`` or view it with ``python -m mujoco.viewer``.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from nanoflie.core.constants import GRAVITY_M_S2
from nanoflie.core.errors import ScenarioError
from nanoflie.models.rooms import ROOMS
from nanoflie.models.specs import VEHICLES, vehicle_spec

HOVER_HEIGHT_M = 1.0
"""Height of the body origin in the vehicle file's ``hover`` keyframe."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "name", help=f"a vehicle ({', '.join(VEHICLES)}) or a room ({', '.join(ROOMS)})"
    )
    parser.add_argument("--out", type=Path, required=True, help="folder for NAME.xml and assets")
    parser.add_argument("--force", action="store_true",
                        help="write into a --out folder that holds no earlier export of NAME")
    parser.add_argument(
        "--vehicle", default="crazyflie1_camera", help="the vehicle standing in an exported room"
    )
    parser.add_argument(
        "--motor-lag-s",
        type=float,
        default=0.0,
        metavar="S",
        help="first-order motor lag as actuator dynamics (0: none; nanoflie: 0.072)",
    )


def run(args: argparse.Namespace) -> int:
    from nanoflie.core.config import check_out_dir

    _check_names(args.name, args.vehicle)
    # An earlier export of the same NAME is rewritten; any other non-empty folder needs --force.
    check_out_dir(args.out, force=args.force,
                  same_run=lambda d: (d / f"{args.name}.xml").is_file())
    path = export_model(args.name, args.out, vehicle=args.vehicle, motor_lag_s=args.motor_lag_s)
    print(f"wrote {path}", file=sys.stderr)
    return 0


def export_model(
    name: str, out_dir: Path, *, vehicle: str = "crazyflie1_camera", motor_lag_s: float = 0.0
) -> Path:
    """Write ``out_dir/name.xml`` (and its assets); returns the XML's path.

    Raises :class:`~nanoflie.core.errors.ScenarioError` for an unknown name or vehicle, a negative
    lag or an ``out_dir`` that is a file.
    """
    if not (math.isfinite(motor_lag_s) and motor_lag_s >= 0.0):
        raise ScenarioError(
            f"--motor-lag-s must be a finite number >= 0 s, got {motor_lag_s}", key="--motor-lag-s"
        )
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise ScenarioError(f"--out {out_dir} is a file; give a folder", key="--out")
    _check_names(name, vehicle)
    from dm_control import mjcf

    if name in VEHICLES:
        root = vehicle_scene(name)
    else:
        from nanoflie.models.world import build_world

        root = build_world(vehicle, name)
    root.model = name
    if motor_lag_s > 0.0:
        for act in root.find_all("actuator"):
            act.dyntype = "filterexact"
            act.dynprm = [motor_lag_s]
    out_dir.mkdir(parents=True, exist_ok=True)
    mjcf.export_with_assets(root, str(out_dir), f"{name}.xml")
    return out_dir / f"{name}.xml"


def _check_names(name: str, vehicle: str) -> None:
    """``name`` a vehicle or a room, ``vehicle`` a vehicle (even where it is not used)."""
    if vehicle not in VEHICLES:
        raise ScenarioError(
            f"unknown vehicle {vehicle!r}; choose one of {', '.join(VEHICLES)}", key="--vehicle"
        )
    if name not in VEHICLES and name not in ROOMS:
        raise ScenarioError(
            f"unknown model {name!r}; choose a vehicle ({', '.join(VEHICLES)}) "
            f"or a room ({', '.join(ROOMS)})",
            key="NAME",
        )


def vehicle_scene(name: str):
    """Vehicle ``name`` on a free joint over a floor, with a light and a ``hover`` keyframe."""
    from dm_control import mjcf

    from nanoflie.models.vehicle import build_vehicle

    spec = vehicle_spec(name)
    root = mjcf.RootElement(model=name)
    root.option.timestep = 0.002
    root.option.gravity = (0.0, 0.0, -GRAVITY_M_S2)
    root.visual.map.znear = 0.002
    root.worldbody.add(
        "geom", name="floor", type="plane", size=(2.0, 2.0, 0.05), rgba=(0.55, 0.55, 0.5, 1.0)
    )
    root.worldbody.add("light", name="top", pos=(0.0, 0.0, 3.0), dir=(0.0, 0.0, -1.0))
    frame = root.attach(build_vehicle(name))
    frame.pos = (0.0, 0.0, spec.rest_height_m)
    frame.add("freejoint")
    hover_n = spec.mass_kg * GRAVITY_M_S2 / 4.0
    root.keyframe.add(
        "key",
        name="hover",
        qpos=(0.0, 0.0, HOVER_HEIGHT_M, 1.0, 0.0, 0.0, 0.0),
        ctrl=(hover_n,) * 4,
    )
    return root
