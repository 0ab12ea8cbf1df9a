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

from nanoflie.core.errors import ScenarioError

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
    shots = _Snapshot(sc, out, seed, kinect_mount, scale)
    older, newer, pinhole = shots.pal_frame(yaw_rate_deg_s)
    shots.corrupted(older, newer, corruption_kind)
    shots.pinhole_vs_fisheye(pinhole)
    shots.depth()
    return shots.written


class _Snapshot:
    """The hovering vehicle's world and the renders of one snapshot, in draw order."""

    THRUST, VBAT = 0.9, 3.9

    def __init__(self, sc, out: Path, seed: int, kinect_mount: str, scale: float):
        import mujoco

        from nanoflie.core.rng import RandomStreams
        from nanoflie.flight.assemble import build_world
        from nanoflie.sim.sensors.kinect import add_kinect
        from nanoflie.sim.sensors.options import PalCameraOptions

        w = sc.world
        start = (w.start_p[0], w.start_p[1], sc.mission.takeoff.height_m)  # hovering
        hover = dataclasses.replace(w, start_p=start)
        world = build_world(sc.vehicle, hover, lambda root: add_kinect(root, kinect_mount))
        self.world, self.model, self.data = world, world.model, world.data
        mujoco.mj_forward(self.model, self.data)
        self.streams = RandomStreams.spawn(seed)  # the camera and Kinect streams of a flight
        base = PalCameraOptions()
        self.opts = dataclasses.replace(
            base,
            interference=dataclasses.replace(base.interference, regulator=sc.vehicle.regulator),
            corruption=dataclasses.replace(base.corruption, enabled=False),
        )
        out.mkdir(parents=True, exist_ok=True)
        self.out, self.scale = out, scale
        self.qa = world.qpos_adr + 3
        self.q0 = self.data.qpos[self.qa : self.qa + 4].copy()
        self.written: list[Path] = []

    def save(self, name: str, image: np.ndarray) -> None:
        import cv2

        if self.scale != 1.0:
            h, w = image.shape[:2]
            size = (max(1, round(w * self.scale)), max(1, round(h * self.scale)))
            image = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
        path = self.out / name
        if not cv2.imwrite(str(path), image):
            raise OSError(f"cannot write {path}")
        self.written.append(path)

    def _at_yaw(self, angle_rad: float) -> None:
        import mujoco

        self.data.qpos[self.qa : self.qa + 4] = _yawed(self.q0, angle_rad)
        mujoco.mj_forward(self.model, self.data)

    def _camera(self, opts):
        from nanoflie.sim.sensors.pal import PalCamera

        return PalCamera(self.model, "cf/pal", opts, self.streams.camera)

    def pal_frame(self, yaw_rate_deg_s: float):
        """The interlaced frame of a yawing vehicle, its two fields, and the pinhole view."""
        opts, data = self.opts, self.data
        with self._camera(opts) as cam:
            older_p, newer_p = opts.older_parity, 1 - opts.older_parity
            self._at_yaw(0.0)
            older = cam.render_field(data, older_p)
            self._at_yaw(math.radians(yaw_rate_deg_s) * opts.field_dt)
            newer = cam.render_field(data, newer_p)
            frame = cam.compose(older.copy(), newer.copy(), t_capture=opts.field_dt,
                                thrust_frac=self.THRUST, vbat_v=self.VBAT, seq=0)
            if frame is None:  # only with drop_prob > 0
                raise RuntimeError("the snapshot frame was dropped")
            self.save("pal_frame.png", _bgr(frame.image))
            self.save("pal_field_older.png", _bgr(older))
            self.save("pal_field_newer.png", _bgr(newer))
            pinhole = cam.render_pinhole(data)
        return older, newer, pinhole

    def corrupted(self, older, newer, corruption_kind: str | None) -> None:
        from nanoflie.sim.sensors.options import KINDS, CorruptionOptions

        weights = {}
        if corruption_kind is not None:
            weights = {f"weight_{kind}": float(kind == corruption_kind) for kind in KINDS}
        forced = dataclasses.replace(
            self.opts, corruption=CorruptionOptions(rate=1.0, rate_max=1.0, **weights))
        with self._camera(forced) as cam:
            bad = cam.compose(older.copy(), newer.copy(), t_capture=self.opts.field_dt,
                              thrust_frac=self.THRUST, vbat_v=self.VBAT, seq=0)
            assert bad is not None and bad.corrupt
            self.save("pal_corrupted.png", _bgr(bad.image))

    def pinhole_vs_fisheye(self, pinhole) -> None:
        import cv2

        from nanoflie.sim.sensors.pal import clean_options

        with self._camera(clean_options(self.opts)) as cam:
            f0 = cam.render_field(self.data, 0)
            f1 = cam.render_field(self.data, 1)
            fish = cam.compose(f0, f1, t_capture=0.0, thrust_frac=0.0, vbat_v=self.VBAT, seq=0)
            assert fish is not None
        h = fish.image.shape[0]
        # the pinhole field has half the rows of the full view: stretch it back to 4:3-ish pixels
        ph, pw = pinhole.shape[:2]
        wide = cv2.resize(pinhole[..., ::-1], (round(pw * h / (2 * ph)), h),
                          interpolation=cv2.INTER_AREA)
        gap = np.full((h, 8, 3), 255, np.uint8)
        self.save("pinhole_vs_fisheye.png", np.hstack([wide, gap, _bgr(fish.image, colour=True)]))

    def depth(self) -> None:
        from nanoflie.sim.sensors.kinect import KinectRig
        from nanoflie.sim.sensors.options import KinectRigOptions

        rig = KinectRig(self.model, "kinect", KinectRigOptions(), self.streams.kinect)
        try:
            depth = rig.render(self.data).depth_m
            k = rig.intrinsics
            self.save("depth_colormap.png", depth_colormap(depth, k.min_range_m, k.max_range_m))
        finally:
            rig.close()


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
    parser.add_argument("--force", action="store_true",
                        help="write into a --out folder that holds files other than PNGs")
    parser.add_argument("--corruption", default=None, metavar="KIND",
                        help="force one corruption kind: row_shift, vertical_shift, contrast, "
                        "snow, lost_rows or blue (default: drawn)")


def run(args: argparse.Namespace) -> int:
    from nanoflie.commands.cli import check_seed
    from nanoflie.core.config import check_out_dir
    from nanoflie.scenario import load_scenario

    check_seed(args.seed)
    if not 0.05 <= args.scale <= 4.0:
        raise ScenarioError(f"--scale must be in 0.05 .. 4, got {args.scale}", key="--scale")
    if not math.isfinite(args.yaw_rate):
        raise ScenarioError(f"--yaw-rate must be a finite number of deg/s, got {args.yaw_rate}",
                            key="--yaw-rate")
    from nanoflie.sim.sensors.options import KINDS

    if args.corruption is not None and args.corruption not in KINDS:
        raise ScenarioError(f"{args.corruption!r} is not allowed; allowed: {', '.join(KINDS)}",
                            key="--corruption")
    # An earlier snapshot's folder (PNGs only) is rewritten; anything else needs --force.
    check_out_dir(args.out, force=args.force,
                  same_run=lambda d: all(f.suffix == ".png" for f in d.iterdir()))
    sc = load_scenario(args.scenario, args.set)
    seed = sc.seed if args.seed is None else args.seed
    print(f"rendering the sensors of {sc.name} (seed {seed}) into {args.out}/ ...",
          file=sys.stderr, flush=True)
    paths = snapshot(sc, args.out, seed=seed, kinect_mount=args.kinect,
                     yaw_rate_deg_s=args.yaw_rate, scale=args.scale,
                     corruption_kind=args.corruption)
    for p in paths:
        print(p)
    return 0
