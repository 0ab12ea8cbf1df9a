"""``nanoflie snapshot SCENARIO --out DIR``: PNGs of the simulated sensors, for looking at them.

The scenario's vehicle hovers at its take-off height in its room, yawing at ``--yaw-rate`` so
the two fields of a frame differ by 20 ms of motion, with a Kinect added on the ``--kinect``
mount. Files written:

* ``pal_frame.png``: the PAL frame with the sensor artefacts (noise, border, motor
  interference when the scenario has no regulator), without transmission corruption;
* ``pal_field_older.png``, ``pal_field_newer.png``: its two fields (288 rows each);
* ``pal_corrupted.png``: the same frame through a forced transmission corruption;
* ``depth_colormap.png``: the Kinect depth, near red to far blue, invalid pixels black;
* ``pinhole_vs_fisheye.png``: the oversized pinhole render beside the clean fisheye frame.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path

import numpy as np

from nanoflie.errors import ScenarioError

FILES = ("pal_frame.png", "pal_field_older.png", "pal_field_newer.png", "pal_corrupted.png",
         "depth_colormap.png", "pinhole_vs_fisheye.png")


def depth_colormap(depth_m: np.ndarray, near_m: float, far_m: float) -> np.ndarray:
    """BGR image of a float depth map: TURBO from near (red) to far (blue), NaN black."""
    import cv2

    valid = np.isfinite(depth_m)
    u = np.zeros(depth_m.shape, np.float32)
    u[valid] = (far_m - depth_m[valid]) / (far_m - near_m)
    grey = np.clip(u * 255.0, 0, 255).astype(np.uint8)
    bgr = cv2.applyColorMap(grey, cv2.COLORMAP_TURBO)
    bgr[~valid] = 0
    return bgr


def _yawed(q_wxyz: np.ndarray, angle_rad: float) -> np.ndarray:
    """``q`` followed by a rotation of ``angle_rad`` about world z."""
    c, s = math.cos(0.5 * angle_rad), math.sin(0.5 * angle_rad)
    w, x, y, z = q_wxyz
    return np.array([c * w - s * z, c * x - s * y, c * y + s * x, c * z + s * w])


def snapshot(sc, out: Path, *, seed: int, kinect_mount: str = "table",
             yaw_rate_deg_s: float = 45.0, scale: float = 1.0,
             corruption_kind: str | None = None) -> list[Path]:
    """Render the snapshot PNGs of scenario ``sc`` into ``out``; returns the paths.

    ``corruption_kind`` (one of ``pal_corruption.KINDS``) forces that kind of corruption;
    None draws it with the configured weights.
    """
    import cv2
    import mujoco

    from nanoflie.assemble import build_world
    from nanoflie.rng import RandomStreams
    from nanoflie.sim.sensors.kinect import KinectRig, KinectRigOptions, add_kinect
    from nanoflie.sim.sensors.pal import PalCamera, PalCameraOptions, clean_options
    from nanoflie.sim.sensors.pal_corruption import KINDS, CorruptionOptions

    w = sc.world
    start = (w.start_p[0], w.start_p[1], sc.mission.takeoff.height_m)  # hovering, not on the floor
    hover = dataclasses.replace(w, start_p=start)
    world = build_world(sc.vehicle, hover, lambda root: add_kinect(root, kinect_mount))
    model, data = world.model, world.data
    mujoco.mj_forward(model, data)
    streams = RandomStreams.spawn(seed)  # the camera and Kinect streams of a flight
    base = PalCameraOptions()
    opts = dataclasses.replace(
        base,
        interference=dataclasses.replace(base.interference, regulator=sc.vehicle.regulator),
        corruption=dataclasses.replace(base.corruption, enabled=False),
    )
    out.mkdir(parents=True, exist_ok=True)
    qa = world.qpos_adr + 3
    q0 = data.qpos[qa : qa + 4].copy()
    thrust, vbat = 0.9, 3.9
    written: list[Path] = []

    def save(name: str, image: np.ndarray) -> None:
        if scale != 1.0:
            size = (max(1, round(image.shape[1] * scale)), max(1, round(image.shape[0] * scale)))
            image = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
        path = out / name
        if not cv2.imwrite(str(path), image):
            raise OSError(f"cannot write {path}")
        written.append(path)

    def at_yaw(angle_rad: float) -> None:
        data.qpos[qa : qa + 4] = _yawed(q0, angle_rad)
        mujoco.mj_forward(model, data)

    with PalCamera(model, "cf/pal", opts, streams.camera) as cam:
        older_p, newer_p = opts.older_parity, 1 - opts.older_parity
        at_yaw(0.0)
        older = cam.render_field(data, older_p)
        at_yaw(math.radians(yaw_rate_deg_s) * opts.field_dt)
        newer = cam.render_field(data, newer_p)
        frame = cam.compose(older.copy(), newer.copy(), t_capture=opts.field_dt,
                            thrust_frac=thrust, vbat_v=vbat, seq=0)
        if frame is None:  # only with drop_prob > 0
            raise RuntimeError("the snapshot frame was dropped")
        save("pal_frame.png", _bgr(frame.image))
        save("pal_field_older.png", _bgr(older))
        save("pal_field_newer.png", _bgr(newer))
        pinhole = cam.render_pinhole(data)
    weights = {}
    if corruption_kind is not None:
        weights = {f"weight_{kind}": float(kind == corruption_kind) for kind in KINDS}
    forced = dataclasses.replace(
        opts, corruption=CorruptionOptions(rate=1.0, rate_max=1.0, **weights))
    with PalCamera(model, "cf/pal", forced, streams.camera) as cam:
        bad = cam.compose(older.copy(), newer.copy(), t_capture=opts.field_dt,
                          thrust_frac=thrust, vbat_v=vbat, seq=0)
        assert bad is not None and bad.corrupt
        save("pal_corrupted.png", _bgr(bad.image))
    clean = clean_options(opts)
    with PalCamera(model, "cf/pal", clean, streams.camera) as cam:
        f0 = cam.render_field(data, 0)
        f1 = cam.render_field(data, 1)
        fish = cam.compose(f0, f1, t_capture=0.0, thrust_frac=0.0, vbat_v=vbat, seq=0)
        assert fish is not None
    h = fish.image.shape[0]
    # the pinhole field has half the rows of the full view: stretch it back to 4:3-ish pixels
    ph, pw = pinhole.shape[:2]
    wide = cv2.resize(pinhole[..., ::-1], (round(pw * h / (2 * ph)), h),
                      interpolation=cv2.INTER_AREA)
    side = np.hstack([wide, np.full((h, 8, 3), 255, np.uint8), _bgr(fish.image, colour=True)])
    save("pinhole_vs_fisheye.png", side)
    rig = KinectRig(model, "kinect", KinectRigOptions(), streams.kinect)
    try:
        depth = rig.render(data).depth_m
        k = rig.intrinsics
        save("depth_colormap.png", depth_colormap(depth, k.min_range_m, k.max_range_m))
    finally:
        rig.close()
    return written


def _bgr(image: np.ndarray, colour: bool = False) -> np.ndarray:
    import cv2

    if image.ndim == 2:
        return cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if colour else image
    return image[..., ::-1]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", help="a scenario name or a YAML path")
    parser.add_argument("--out", type=Path, required=True, help="folder for the PNGs")
    parser.add_argument("--seed", type=int, default=None, help="random seed")
    parser.add_argument("--set", action="append", default=[], metavar="KEY.PATH=VALUE",
                        help="override a scenario value")
    parser.add_argument("--kinect", choices=["table", "ceiling"], default="table",
                        help="Kinect mount (table: 1 m behind the vehicle, looking along +x)")
    parser.add_argument("--yaw-rate", type=float, default=45.0, metavar="DEG_S",
                        help="vehicle yaw rate between the two fields")
    parser.add_argument("--scale", type=float, default=1.0, help="resize every PNG by this")
    parser.add_argument("--corruption", default=None, metavar="KIND",
                        help="force one corruption kind: row_shift, vertical_shift, contrast, "
                        "snow, lost_rows or blue (default: drawn)")


def run(args: argparse.Namespace) -> int:
    from nanoflie.scenario import load_scenario

    sc = load_scenario(args.scenario, args.set)
    if not 0.05 <= args.scale <= 4.0:
        raise ScenarioError(f"--scale must be in 0.05 .. 4, got {args.scale}", key="--scale")
    from nanoflie.sim.sensors.pal_corruption import KINDS

    if args.corruption is not None and args.corruption not in KINDS:
        raise ScenarioError(f"{args.corruption!r} is not allowed; allowed: {', '.join(KINDS)}",
                            key="--corruption")
    seed = sc.seed if args.seed is None else args.seed
    print(f"rendering the sensors of {sc.name} (seed {seed}) into {args.out}/ ...",
          file=sys.stderr, flush=True)
    paths = snapshot(sc, args.out, seed=seed, kinect_mount=args.kinect,
                     yaw_rate_deg_s=args.yaw_rate, scale=args.scale,
                     corruption_kind=args.corruption)
    for p in paths:
        print(p)
    return 0
