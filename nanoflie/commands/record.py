"""``nanoflie record SCENARIO --out DIR``: fly a scenario and write a EuRoC-layout dataset.

Layout under ``DIR/mav0/`` (timestamps are integer nanoseconds of sim time)::

    cam0/data/<t_ns>.png, data.csv   PAL frames (interlaced, all artefacts), t = t_capture
    cam0/sensor.yaml                 FOV intrinsics, nanoflie schema (geometry/camera_yaml.py)
    cam0/T_BS.yaml                   camera pose in the body frame (EuRoC T_BS) and rate_hz
    cam0/timing.csv                  t_capture, t_receive, seq, corrupt of each written frame
    cam0/video.avi                   the same frames as MJPG at the camera rate
    imu0/data.csv, sensor.yaml       gyro and accelerometer at the firmware rate loop rate
    state_groundtruth_estimate0/data.csv   true pose, velocity and IMU biases at 250 Hz
    baro0/data.csv, baro_ref0/data.csv     MS5611 on the vehicle and on the base station
    attitude0/data.csv               onboard attitude telemetry as received (t of the message)
    depth0/data/<t_ns>.png, data.csv, sensor.yaml   Kinect depth, uint16 mm (if the world has
                                     a camera named ``kinect``)
    scenario.yaml                    the scenario as flown (``nanoflie slam`` replays its
                                     VI-SLAM start procedure)
    recording.yaml                   the manifest: ``complete: false`` while recording, replaced
                                     by ``complete: true`` and the row counts as the last write

The recorder is a :class:`~nanoflie.pose_sources.context.FlightObserver`: it renders and samples on
its own schedule and never changes the flight.

Crash-safe: every csv row (ground truth included) is flushed as it is written, and an image is
written before its row, so a killed ``record`` leaves whole rows whose frames exist, and a
manifest that says the recording is incomplete; :func:`nanoflie.analysis.dataset.load_euroc` then
warns and keeps the prefix every stream covers. Recording into a folder that holds an earlier
recording first deletes the files the recorder writes (nothing else); a ``mav0/`` that holds a
dataset of someone else is refused unless ``force``.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
from pathlib import Path
from typing import Any

import numpy as np

from nanoflie.analysis.dataset import RECORDING_MANIFEST, SCENARIO_FILE
from nanoflie.core.constants import DEG_PER_RAD, GRAVITY_M_S2
from nanoflie.core.errors import ScenarioError
from nanoflie.pose_sources.context import FlightContext, FlightObserver

_CAMERA_KEY, _KINECT_KEY = 101, 102  # SeedSequence spawn keys for the recorder's own sensors


def t_ns(t: float) -> int:
    return int(round(t * 1e9))


class _Csv:
    """A csv file written row by row; line-buffered, so each row reaches the file whole."""

    def __init__(self, path: Path, header: str):
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self.rows = 0
        self._f = path.open("w", buffering=1)
        self._f.write(header + "\n")

    def write(self, stamp: int, *values: Any) -> None:
        cells = [str(stamp)] + [v if isinstance(v, str) else repr(float(v)) for v in values]
        self._f.write(",".join(cells) + "\n")
        self.rows += 1

    def close(self) -> None:
        self._f.close()


class EurocRecorder(FlightObserver):
    """Writes the flight as a EuRoC-layout dataset under ``out/mav0``."""

    def __init__(self, out: str | Path, seed: int, *, camera_options=None, gt_hz: float = 250.0,
                 kinect_hz: float = 30.0, video: bool = True, camera: bool = True,
                 force: bool = False):
        self.root = Path(out) / "mav0"
        self.seed = seed
        self.force = force
        self._prepared = False
        self.camera_options = camera_options
        self.gt_period = 1.0 / gt_hz
        self.kinect_period = 1.0 / kinect_hz
        self.video = video
        self.camera_enabled = camera
        self.counts: dict[str, int] = {}
        self._csv: dict[str, _Csv] = {}
        self._due: dict[str, float] = {}
        self._cam = None
        self._rig = None
        self._writer = None

    def _rng(self, key: int) -> np.random.Generator:
        return np.random.default_rng(np.random.SeedSequence(self.seed, spawn_key=(key,)))

    # -- setup ----------------------------------------------------------------------------
    def start(self, ctx: FlightContext) -> None:
        import yaml

        self.ctx = ctx
        v = ctx.vehicle
        self.vehicle = v
        self.dt = v.dt
        self.gt_period = max(1, round(self.gt_period / v.dt)) * v.dt  # on the physics grid
        self.imu_period = 1.0 / v.profile.rate_hz
        self._n = {"imu": 0, "gt": 0, "field": 0, "depth": 0}
        self.prepare()
        self.root.mkdir(parents=True, exist_ok=True)
        self._write_manifest({"complete": False})
        from nanoflie.analysis.trajectory import _EUROC_HEADER

        self._csv["groundtruth"] = _Csv(self.root / "state_groundtruth_estimate0/data.csv",
                                        _EUROC_HEADER)
        self._csv["imu"] = _Csv(self.root / "imu0/data.csv",
                                "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],"
                                "w_RS_S_z [rad s^-1],a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],"
                                "a_RS_S_z [m s^-2]")
        self._write_imu_yaml(yaml)
        self._write_scenario_yaml(yaml, ctx)
        self._due["imu"] = self.dt  # the firmware tick at 0 has run one physics step later
        self._due["gt"] = 0.0
        self._csv["att"] = _Csv(self.root / "attitude0/data.csv",
                                "#timestamp [ns],q_w,q_x,q_y,q_z,roll [deg],pitch [deg],"
                                "yaw [deg]")
        self._baro = v.baro_source
        if self._baro is not None:
            header = "#timestamp [ns],pressure [Pa],temperature [degC],asl [m]"
            self._csv["baro"] = _Csv(self.root / "baro0/data.csv", header)
            self._last_baro = {"baro": -1.0, "baro_ref": -1.0}
            if self._baro.reference is not None:
                self._csv["baro_ref"] = _Csv(self.root / "baro_ref0/data.csv", header)
            self._due["baro"] = 0.0
        if self.camera_enabled:
            self._start_camera(ctx, yaml)
        self._start_kinect(ctx, yaml)

    def _write_scenario_yaml(self, yaml, ctx: FlightContext) -> None:
        """The scenario as flown (overrides applied): `nanoflie slam` reads its start procedure."""
        from nanoflie.core.config import to_dict

        doc = to_dict(ctx.scenario)
        (self.root / SCENARIO_FILE).write_text(yaml.safe_dump(doc, sort_keys=False))

    def _write_imu_yaml(self, yaml) -> None:
        o = self.vehicle.options.imu
        doc = {
            "sensor_type": "imu",
            "comment": "MPU-6050 as the firmware reads it (bias-calibrated after start-up)",
            "T_BS": {"cols": 4, "rows": 4, "data": np.eye(4).ravel().tolist()},
            "rate_hz": float(self.vehicle.profile.rate_hz),
            "gyroscope_noise_density": o.gyro_density_deg_s_rthz / DEG_PER_RAD,
            "gyroscope_random_walk": o.gyro_bias_walk_deg_s_rts / DEG_PER_RAD,
            "accelerometer_noise_density": o.acc_density_ug_rthz * 1e-6 * GRAVITY_M_S2,
            "accelerometer_random_walk": 0.0,
        }
        (self.root / "imu0/sensor.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))

    def _start_camera(self, ctx: FlightContext, yaml) -> None:
        import dataclasses

        import cv2

        from nanoflie.core.geometry.camera_yaml import save_camera_yaml
        from nanoflie.sim.sensors.options import PalCameraOptions
        from nanoflie.sim.sensors.pal import PalCamera

        opts = self.camera_options
        if opts is None:
            base = PalCameraOptions()
            opts = dataclasses.replace(base, interference=dataclasses.replace(
                base.interference, regulator=ctx.scenario.vehicle.regulator))
        model, data = ctx.world.model, ctx.world.data
        self._cam = PalCamera(model, "cf/pal", opts, self._rng(_CAMERA_KEY))
        self.fps = opts.fps
        self.field_dt = opts.field_dt
        self._older_parity = opts.older_parity
        self._fields: list[np.ndarray] = []
        (self.root / "cam0/data").mkdir(parents=True, exist_ok=True)
        self._csv["cam"] = _Csv(self.root / "cam0/data.csv", "#timestamp [ns],filename")
        self._csv["cam_timing"] = _Csv(self.root / "cam0/timing.csv",
                                       "#t_capture [ns],t_receive [ns],seq,corrupt")
        cam = self._cam.intrinsics()
        save_camera_yaml(self.root / "cam0/sensor.yaml", cam)
        T_BS = camera_T_BS(model, data, "cf/pal", ctx.world.vehicle_body)
        doc = {"T_BS": {"cols": 4, "rows": 4, "data": T_BS.ravel().tolist()},
               "rate_hz": float(opts.fps),
               "comment": "p_B = T_BS p_C; C is x right, y down, z forward"}
        (self.root / "cam0/T_BS.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
        if self.video:
            fourcc = cv2.VideoWriter_fourcc(*"MJPG")
            self._writer = cv2.VideoWriter(str(self.root / "cam0/video.avi"), fourcc, opts.fps,
                                           (cam.width, cam.height), opts.colour)
            if not self._writer.isOpened():
                raise RuntimeError("OpenCV cannot write MJPG video here")
        self._due["field"] = 0.0

    def _start_kinect(self, ctx: FlightContext, yaml) -> None:
        import mujoco

        model = ctx.world.model
        if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "kinect") < 0:
            return
        from nanoflie.sim.sensors.kinect import KinectRig
        from nanoflie.sim.sensors.options import KinectRigOptions

        self._rig = KinectRig(model, "kinect", KinectRigOptions(), self._rng(_KINECT_KEY))
        k = self._rig.intrinsics
        (self.root / "depth0/data").mkdir(parents=True, exist_ok=True)
        self._csv["depth"] = _Csv(self.root / "depth0/data.csv", "#timestamp [ns],filename")
        T = self._rig.T_KtoW(ctx.world.data)
        doc = {"sensor_type": "depth", "comment": "Kinect v1, uint16 mm, 0 = invalid",
               "T_WS": {"cols": 4, "rows": 4, "data": T.ravel().tolist()},
               "rate_hz": 1.0 / self.kinect_period, "resolution": [k.width, k.height],
               "intrinsics": [k.fx, k.fy, k.cx, k.cy], "depth_scale_m": 0.001}
        (self.root / "depth0/sensor.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
        self._due["depth"] = 0.0

    # -- the schedule ---------------------------------------------------------------------
    def next_event_t(self) -> float:
        return min(self._due.values()) if self._due else float("inf")

    def advance(self, t: float) -> None:
        due = self._due
        eps = 1e-9
        if t >= due.get("imu", np.inf) - eps:
            self._imu(t)
        if t >= due.get("gt", np.inf) - eps:
            self._groundtruth(t)
        if t >= due.get("baro", np.inf) - eps:
            self._sample_baro(t)
        if t >= due.get("field", np.inf) - eps:
            self._field(t)
        if t >= due.get("depth", np.inf) - eps:
            self._depth(t)

    def _imu(self, t: float) -> None:
        v = self.vehicle
        g, a = v.gyro_deg, v.acc_g
        t_tick = self._n["imu"] * self.imu_period
        self._csv["imu"].write(t_ns(t_tick),
                               g[0] / DEG_PER_RAD, g[1] / DEG_PER_RAD, g[2] / DEG_PER_RAD,
                               a[0] * GRAVITY_M_S2, a[1] * GRAVITY_M_S2, a[2] * GRAVITY_M_S2)
        self._n["imu"] += 1
        self._due["imu"] = self._n["imu"] * self.imu_period + self.dt

    def _groundtruth(self, t: float) -> None:
        v = self.vehicle
        s = v.truth()
        bw = np.array(v.imu.gyro_bias, float)
        if v.calibrator.calibrated:
            bw = bw - np.asarray(v.calibrator.bias, float) / DEG_PER_RAD
        self._csv["groundtruth"].write(t_ns(s.t), *s.p_BinW, *s.q_WtoB_wxyz, *s.v_BinW, *bw,
                                       *np.asarray(v.imu.acc_bias, float))
        self._n["gt"] += 1
        self._due["gt"] = self._n["gt"] * self.gt_period

    def _sample_baro(self, t: float) -> None:
        baro = self._baro
        for name, sensor in (("baro", baro), ("baro_ref", baro.reference)):
            if sensor is None:
                continue
            s = sensor(t)
            if s.t != self._last_baro[name]:
                self._last_baro[name] = s.t
                self._csv[name].write(t_ns(s.t), s.pressure_pa, s.temperature_c, s.asl_m)
        nxt = baro.next_conversion_t
        if baro.reference is not None:
            nxt = min(nxt, baro.reference.next_conversion_t)
        self._due["baro"] = nxt

    def _field(self, t: float) -> None:
        v = self.vehicle
        k, i = divmod(self._n["field"], 2)
        parity = self._older_parity if i == 0 else 1 - self._older_parity
        self._fields.append(self._cam.render_field(v.data, parity))
        self._n["field"] += 1
        t0 = (k + 1) / self.fps if i == 1 else k / self.fps + self.field_dt
        self._due["field"] = t0
        if i == 0:
            return
        older, newer = self._fields
        self._fields = []
        t_capture = k / self.fps + self.field_dt  # the newer field's time
        frame = self._cam.compose(older, newer, t_capture=t_capture,
                                  thrust_frac=v.thrust_fraction,
                                  vbat_v=v.battery.vbat, seq=k)
        if frame is None:
            self.counts["dropped_frames"] = self.counts.get("dropped_frames", 0) + 1
            return
        import cv2

        stamp = t_ns(frame.t_capture)
        name = f"{stamp}.png"
        image = frame.image if frame.image.ndim == 2 else frame.image[..., ::-1]
        cv2.imwrite(str(self.root / "cam0/data" / name), image)
        self._csv["cam"].write(stamp, name)
        self._csv["cam_timing"].write(stamp, str(t_ns(frame.t_receive)), str(frame.seq),
                                      str(int(frame.corrupt)))
        if self._writer is not None:
            self._writer.write(image)

    def _depth(self, t: float) -> None:
        import cv2

        from nanoflie.sim.sensors.kinect_noise import to_uint16_mm

        self.ctx.world.sync()
        frame = self._rig.render(self.ctx.world.data)
        stamp = t_ns(t)
        name = f"{stamp}.png"
        cv2.imwrite(str(self.root / "depth0/data" / name), to_uint16_mm(frame.depth_m))
        self._csv["depth"].write(stamp, name)
        self._n["depth"] += 1
        self._due["depth"] = self._n["depth"] * self.kinect_period

    # -- telemetry and the end --------------------------------------------------------------
    def on_telemetry(self, message: object) -> None:
        from nanoflie.core.messages import Attitude

        if isinstance(message, Attitude) and "att" in self._csv:
            q = message.q_WtoB_wxyz
            self._csv["att"].write(t_ns(message.t), q[0], q[1], q[2], q[3], message.roll_deg,
                                   message.pitch_deg, message.yaw_deg)

    def finish(self, result: Any) -> None:
        for name, csv in self._csv.items():
            csv.close()
            self.counts[name] = csv.rows
        if self._writer is not None:
            self._writer.release()
        if self._cam is not None:
            self._cam.close()
        if self._rig is not None:
            self._rig.close()
        if result is not None:  # None: the flight raised (or was interrupted) part-way
            self._write_manifest({"complete": True, "duration_s": float(result.duration_s),
                                  "stable": bool(result.stable),
                                  "rows": {k: int(n) for k, n in sorted(self.counts.items())}})

    # -- the folder -------------------------------------------------------------------------
    def prepare(self) -> None:
        """Make ``root`` ready: delete an earlier recording's files there, or refuse the folder.

        Raises:
            ScenarioError: ``root`` cannot be written, or it holds files but no recording of
                ``nanoflie record`` (no manifest, no ``attitude0/``) and ``force`` is false.
        """
        if self._prepared:
            return
        try:
            self.root.mkdir(parents=True, exist_ok=True)
            if not os.access(self.root, os.W_OK | os.X_OK):
                raise PermissionError(13, "Permission denied")
        except OSError as exc:
            raise ScenarioError(f"cannot write the dataset here ({exc.strerror})",
                                file=str(self.root), key="--out") from None
        self._prepared = True
        if not any(self.root.iterdir()):
            return
        ours = (self.root / RECORDING_MANIFEST).exists() or (self.root / "attitude0").is_dir()
        if not ours and not self.force:
            self._prepared = False
            raise ScenarioError("the folder holds a dataset that `nanoflie record` did not write "
                                f"(no {RECORDING_MANIFEST}); choose another --out or delete it",
                                file=str(self.root), key="--out")
        clear_recording(self.root)

    def _write_manifest(self, fields: dict) -> None:
        import yaml

        doc = {"recorder": "nanoflie record", "seed": int(self.seed), **fields}
        path = self.root / RECORDING_MANIFEST
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(yaml.safe_dump(doc, sort_keys=False))
        os.replace(tmp, path)  # atomic: the manifest is either the old or the new one


_OWNED_FILES = (
    "cam0/data.csv", "cam0/timing.csv", "cam0/sensor.yaml", "cam0/T_BS.yaml", "cam0/video.avi",
    "imu0/data.csv", "imu0/sensor.yaml", "state_groundtruth_estimate0/data.csv",
    "baro0/data.csv", "baro_ref0/data.csv", "attitude0/data.csv",
    "depth0/data.csv", "depth0/sensor.yaml", RECORDING_MANIFEST, RECORDING_MANIFEST + ".tmp",
    SCENARIO_FILE, "camchain.yaml", "mocap0/data.csv",  # the last two: --layout tumvi
)
_OWNED_IMAGES = ("cam0/data", "depth0/data")
_STAMP_PNG = re.compile(r"[0-9]+\.png")


def clear_recording(root: Path) -> int:
    """Delete the files ``nanoflie record`` writes under ``root`` (a ``mav0/``), and the folders
    they leave empty; any other file stays. Returns the number of files deleted."""
    gone = 0
    for folder in _OWNED_IMAGES:
        if (root / folder).is_dir():
            for p in (root / folder).iterdir():
                if _STAMP_PNG.fullmatch(p.name) and p.is_file():
                    p.unlink()
                    gone += 1
    for name in _OWNED_FILES:
        if (root / name).is_file():
            (root / name).unlink()
            gone += 1
    folders = {str(Path(n).parent) for n in _OWNED_FILES} | set(_OWNED_IMAGES)
    for folder in sorted(folders, key=len, reverse=True):  # data/ before its sensor folder
        if folder != "." and (root / folder).is_dir() and not any((root / folder).iterdir()):
            (root / folder).rmdir()
    return gone


def camera_T_BS(model, data, camera_name: str, body_id: int) -> np.ndarray:
    """EuRoC T_BS of a MuJoCo camera: p_B = T_BS p_C, C the OpenCV frame (z forward)."""
    import mujoco

    cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera_name)
    R_BtoW = data.xmat[body_id].reshape(3, 3)
    R_CtoW = data.cam_xmat[cam].reshape(3, 3) @ np.diag([1.0, -1.0, -1.0])
    T = np.eye(4)
    T[:3, :3] = R_BtoW.T @ R_CtoW
    T[:3, 3] = R_BtoW.T @ (data.cam_xpos[cam] - data.xpos[body_id])
    return T


# ------------------------------------------------------------------------------------ CLI


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", help="a scenario name or a YAML path")
    parser.add_argument("--out", type=Path, required=True, help="dataset folder (gets mav0/)")
    parser.add_argument("--seed", type=int, default=None, help="random seed")
    parser.add_argument("--duration", type=float, default=None, help="sim seconds to record")
    parser.add_argument("--set", action="append", default=[], metavar="KEY.PATH=VALUE",
                        help="override a scenario value")
    parser.add_argument("--clean", action="store_true", help="camera frames without artefacts")
    parser.add_argument("--no-video", action="store_true", help="skip cam0/video.avi")
    parser.add_argument("--force", action="store_true",
                        help="record even into a mav0/ that holds a dataset of someone else "
                             "(its files of the recorder's layout are deleted)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    parser.add_argument("--layout", choices=("euroc", "tumvi"), default="euroc",
                        help="tumvi: rewrite the recording as TUM-VI publishes it (512x512 "
                             "equidistant fisheye cam0 from clean frames, camchain.yaml, mocap0/;"
                             " no barometer or attitude)")


def run(args: argparse.Namespace) -> int:
    from nanoflie.commands.cli import check_duration, check_seed
    from nanoflie.flight.sim import fly
    from nanoflie.scenario import load_scenario

    check_seed(args.seed)
    check_duration(args.duration)
    sc = load_scenario(args.scenario, args.set)
    seed = sc.seed if args.seed is None else args.seed
    if not sc.vehicle.camera_powered:  # even with --quiet: the dataset will have no cam0/
        print(f"warning: scenario {sc.name} has no camera (vehicle.camera_powered is false); "
              "the dataset gets no cam0/ and `nanoflie slam` cannot run on it", file=sys.stderr)
    camera_options = None
    if args.clean or args.layout == "tumvi":
        from nanoflie.sim.sensors.pal import clean_options

        camera_options = clean_options()
    video = not args.no_video and args.layout == "euroc"
    rec = EurocRecorder(args.out, seed, camera_options=camera_options, video=video,
                        camera=sc.vehicle.camera_powered, force=args.force)
    rec.prepare()  # refuse a foreign folder before flying
    total = sc.duration_s if args.duration is None else min(args.duration, sc.duration_s)
    if args.quiet:
        result = fly(sc, seed=seed, duration_s=args.duration, observers=[rec])
    else:
        from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

        with Progress(TextColumn("[bold]{task.description}"), BarColumn(),
                      TextColumn("{task.completed:.1f}/{task.total:.1f} s sim"),
                      TimeRemainingColumn(), transient=True) as bar:
            task = bar.add_task(f"recording {sc.name} (seed {seed})", total=total)
            result = fly(sc, seed=seed, duration_s=args.duration, observers=[rec],
                         progress=lambda t, T: bar.update(task, completed=t, total=T))
    if not args.quiet:
        c = rec.counts
        print(f"recorded {result.duration_s:.2f} s of {sc.name} into {rec.root}/: "
              f"{c.get('cam', 0)} frames ({c.get('dropped_frames', 0)} dropped), "
              f"{c.get('imu', 0)} IMU, {c.get('groundtruth', 0)} ground truth, "
              f"{c.get('baro', 0)} baro, {c.get('baro_ref', 0)} baro_ref, "
              f"{c.get('att', 0)} attitude, {c.get('depth', 0)} depth")
        if not result.stable:
            print(f"warning: the flight failed: {result.failure}", file=sys.stderr)
    if args.layout == "tumvi" and rec._cam is not None:
        from nanoflie.pose_sources.vislam_tumvi import to_tumvi

        to_tumvi(rec.root, rec._older_parity)
    return 0
