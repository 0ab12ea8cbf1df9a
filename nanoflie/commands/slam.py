"""``nanoflie slam DATASET_DIR [--camera CAMERA.yaml] [--out DIR]``: the VI-SLAM on a dataset.

Reads a EuRoC-layout folder with :func:`nanoflie.analysis.dataset.load_euroc` (``nanoflie record``
output or a real EuRoC sequence), runs :class:`VisualInertialSlam` on ``cam0`` and writes
``estimate.tum``, ``ground_truth.tum`` (when the dataset has one) and ``metrics.json`` with the
ATE after SE(3) and Sim(3) alignment (evo's ``-a`` and ``-as``).

The rotation prior is the dataset's ``attitude0`` (the onboard estimate nanoflie records).
Without one (EuRoC, TUM-VI: a raw IMU) the SLAM runs with ``rotation: gyro``: the images give
the attitude, the gyro carries it from frame to frame, and the gyro bias, gravity and scale come
from the visual-inertial start in motion (estimation/vislam/motion_start.py); a standstill
before the first frame gives the gyro bias at once. The scale comes from ``baro0`` (and
``baro_ref0``) when present, else from ``--scale``. Frames are interlaced PAL when the camera
model is FOV.

Preprocessing per camera (``--pal-checks``): the PAL corrupt-frame check and the airframe
occlusion mask run on nanoflie's own PAL recordings (FOV camera) and not on EuRoC or TUM-VI
cameras (``auto``); ``on`` / ``off`` force the check.

Start procedure (``--scenario``): a recording of ``nanoflie record`` holds the scenario it flew
(``mav0/scenario.yaml``); its ``pose_source.vislam`` start procedure is replayed as the online
source runs it: no frame before ``start_s`` (the first keyframe on the ground), the scenario's
SLAM options (``init.min_wait_s``: the second keyframe after the lift; the scale method), the
anchor at the first ground-truth pose and the lift as the fixed baseline. ``--start-s`` and
``--init-wait-s`` override it; ``--scenario none`` ignores it (the SLAM's defaults).

Failure is a result: ``metrics.json`` has ``estimator.status`` (``ok``, ``not_initialised``,
``lost``), ``initialised``, ``lost_s`` and ``reason``, and frames rejected by reason; a status
other than ``ok`` is printed on stderr, and a run that gave no pose exits 1. Each map of the
run is a segment, scored on its own (``segments``; sources/vislam_segments.py); ``coverage``
says how much of the run has poses and ``estimator.notes`` what happened (no motion, scale not
observable, lost at t, re-initialised k times, poses for only a fraction of the frames), which
is printed on stderr whatever the exit code.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

SCALES = ("auto", "baro", "imu", "fixed_baseline", "scene_depth")
PAL_CHECKS = ("auto", "on", "off")
NO_MOTION = "no motion, not initialised: the IMU shows a standstill over every frame"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dataset", metavar="DATASET_DIR", help="EuRoC layout: DIR/mav0/...")
    parser.add_argument("--camera", metavar="CAMERA.yaml", default=None,
                        help="camera model (default: the dataset's cam0/sensor.yaml, or "
                        "TUM-VI's camchain.yaml)")
    parser.add_argument("--out", metavar="DIR", default=None,
                        help="output folder (default: runs/slam-<dataset name>)")
    parser.add_argument("--scale", choices=SCALES, default="auto",
                        help="map scale: auto = the scenario's method, else baro when the "
                        "dataset has one, else imu (visual-inertial alignment) when it has "
                        "imu0, else scene_depth")
    parser.add_argument("--pal-checks", choices=PAL_CHECKS, default="auto",
                        help="PAL corrupt-frame check: auto = on for nanoflie's FOV (PAL) "
                        "recordings, off for EuRoC / TUM-VI cameras")
    parser.add_argument("--scenario", metavar="SCENARIO", default=None,
                        help="the start procedure's scenario, a name or a YAML path (default: "
                        "the dataset's "
                        "mav0/scenario.yaml when it has one; 'none': the SLAM's defaults)")
    parser.add_argument("--start-s", type=float, default=None,
                        help="feed no frame captured before this (default: the scenario's "
                        "pose_source.vislam.start_s, else 0)")
    parser.add_argument("--init-wait-s", type=float, default=None,
                        help="the first map's second frame this long after the first at least "
                        "(default: the scenario's slam.init.min_wait_s)")
    parser.add_argument("--max-lost-s", type=float, default=2.0,
                        help="a longer lost episode makes the outcome 'lost'")
    parser.add_argument("--seed", type=int, default=0, help="RANSAC seed")
    parser.add_argument("--max-frames", type=int, default=0, help="stop after N frames (0: all)")
    parser.add_argument("--min-coverage", type=float, default=0.85,
                        help="a run with poses for fewer of its frames says so on stderr")
    parser.add_argument("--force", action="store_true",
                        help="write into --out even when it holds files of another run")


def _attitudes(ds, start=None):
    """(t (N,), q_WtoB (N, 4)) from attitude0, or a Mahony filter on imu0.

    With ``start`` (an IMU standstill, vislam/imu_init.py) the filter starts at the attitude
    gravity gives and the gyro bias of the standstill is removed; without one it starts level.
    """
    import numpy as np

    from nanoflie.core.errors import ScenarioError
    from nanoflie.firmware.mahony import MahonyFilter

    if ds.attitude is not None:
        return ds.attitude.t, ds.attitude.q_WtoB_wxyz
    if ds.imu is None:
        raise ScenarioError("the dataset has neither attitude0/ nor imu0/ for the rotation prior",
                            file=str(ds.root))
    f = MahonyFilter()
    t = ds.imu.t
    bias = np.zeros(3) if start is None else start.gyro_bias_rad_s
    g = np.degrees(ds.imu.gyro_B_rad_s - bias)
    a = ds.imu.acc_B_m_s2
    q = np.empty((len(t), 4))
    if start is not None:
        f.reset(tuple(float(x) for x in start.q_BtoW_wxyz))
    for k in range(len(t)):
        dt = t[k] - t[k - 1] if k else 0.0
        if k == 0 and start is None:  # start level with the first accelerometer reading
            for _ in range(200):
                f.update(0.0, 0.0, 0.0, *a[0], 0.01)
        f.update(*g[k], *a[k], dt)
        q[k] = f.q_wxyz
    return t, q


def _imu_start_block(ds, start, t_att, q_att) -> dict:
    """The standstill, the attitude and bias it gave, and the tilt error 1 s in (vs the truth)."""
    import numpy as np

    from nanoflie.core.geometry.rotation import quat_to_R
    from nanoflie.estimation.vislam.imu_init import tilt_error_deg

    if start is None:
        return {"standstill": False}
    block: dict = {"standstill": True, "t0": start.t0, "t1": start.t1,
                   "static_frac": float(start.static.mean()),
                   "roll_pitch_deg": list(start.roll_pitch_deg),
                   "gyro_bias_rad_s": start.gyro_bias_rad_s.tolist()}
    gt = ds.groundtruth.traj if ds.groundtruth is not None else None
    if gt is not None and len(gt) and len(t_att):
        t1 = min(float(t_att[0]) + 1.0, float(gt.t[-1]), float(t_att[-1]))
        i = int(np.argmin(np.abs(t_att - t1)))
        j = int(np.argmin(np.abs(gt.t - t1)))
        block["tilt_error_deg_1s"] = tilt_error_deg(quat_to_R(q_att[i]), quat_to_R(gt.q_wxyz[j]))
        block["tilt_error_at_s"] = float(t_att[i] - t_att[0])
    return block


def _scale_method(args: argparse.Namespace, ds, sc=None) -> str:
    """The ``--scale`` choice with ``auto`` resolved: the scenario's method when there is one,
    else baro when the dataset has baro0/."""
    from nanoflie.core.errors import ScenarioError

    method = args.scale
    no_baro = "imu" if ds.imu is not None else "scene_depth"
    if method == "auto" and sc is not None:
        method = sc.pose_source.vislam.slam.scale.method
        if method == "baro" and ds.baro is None:
            method = no_baro
    if method == "auto":
        method = "baro" if ds.baro is not None else no_baro
    if method == "baro" and ds.baro is None:
        raise ScenarioError("--scale baro needs baro0/ in the dataset", key="--scale")
    if method == "imu" and ds.imu is None:
        raise ScenarioError("--scale imu needs imu0/ in the dataset", key="--scale")
    return method


def source_kind(camera) -> str:
    """The preprocessing defaults' source kind of a camera model (preprocess.SOURCE_KINDS)."""
    from nanoflie.core.geometry.camera_models import EquidistantCamera, FovCamera

    if isinstance(camera, FovCamera):
        return "pal"
    return "tumvi" if isinstance(camera, EquidistantCamera) else "euroc"


def load_start_procedure(args: argparse.Namespace, ds):
    """The scenario whose start procedure is replayed (``--scenario``), or None."""
    from nanoflie.analysis.dataset import SCENARIO_FILE
    from nanoflie.scenario import load_scenario

    path = getattr(args, "scenario", None)
    if path == "none":
        return None
    if path is None:
        if not (ds.root / SCENARIO_FILE).is_file():
            return None
        path = str(ds.root / SCENARIO_FILE)
    return load_scenario(path)


def _slam_options(ds, method: str, kind: str = "pal", pal_checks: str = "auto", sc=None,
                  init_wait_s: float | None = None):
    """SlamOptions for this dataset: the scenario's (``sc``) with its start procedure, else
    the defaults; the scale method, the preprocessing defaults of its kind of camera, and
    cam0's extrinsics when it has them."""
    import dataclasses

    import numpy as np

    from nanoflie.estimation.vislam.options import SlamOptions
    from nanoflie.estimation.vislam.preprocess import options_for_source
    from nanoflie.pose_sources.vislam_pipeline import start_procedure_changes

    base = SlamOptions() if sc is None else sc.pose_source.vislam.slam
    if sc is not None:  # the anchor where the vehicle rests, as the online source has it
        gt = ds.groundtruth.traj if ds.groundtruth is not None else None
        p0 = gt.p[0] if gt is not None and len(gt) else None
        base = dataclasses.replace(base, **start_procedure_changes(sc, p0))
    if init_wait_s is not None:
        base = dataclasses.replace(base, init=dataclasses.replace(base.init,
                                                                  min_wait_s=init_wait_s))
    checks = None if pal_checks == "auto" else pal_checks == "on"
    changes: dict = {"scale": dataclasses.replace(base.scale, method=method),
                     "rotation": "gyro" if raw_imu(ds) else base.rotation,
                     "use_frame_capture_time": True,
                     "preprocess": options_for_source(kind, base.preprocess, checks)}
    if raw_imu(ds):  # the BA's result within 0.2 s at 20 Hz, as a free core gives it
        changes["optimiser"] = dataclasses.replace(base.optimiser,
                                                   merge_after_frames=RAW_IMU_MERGE_FRAMES)
    if ds.cam0_T_BS is not None:
        T = np.asarray(ds.cam0_T_BS, float)
        changes["R_CtoB"] = tuple(tuple(float(x) for x in row) for row in T[:3, :3])
        changes["p_CinB"] = tuple(float(x) for x in T[:3, 3])
    return dataclasses.replace(base, **changes)


# deterministic BA hand-off for a raw-IMU dataset (docs/vislam.md, "start in motion"): a
# hand-held camera turning at 50 deg/s leaves the BA's window before the default 12 frames
RAW_IMU_MERGE_FRAMES = 4


def raw_imu(ds) -> bool:
    """A raw IMU and no onboard attitude (EuRoC, TUM-VI): the SLAM's ``rotation: gyro``."""
    return ds.attitude is None and ds.imu is not None


def _baro_stream(ds) -> list:
    """``(t, Baro, is_reference)`` of baro0 and baro_ref0, in time order."""
    from nanoflie.core.messages import Baro

    baro = [] if ds.baro is None else [
        (t, Baro(t, p, c, a), False) for t, p, c, a in zip(
            ds.baro.t, ds.baro.pressure_pa, ds.baro.temperature_c, ds.baro.asl_m, strict=True)]
    if ds.baro_ref is not None:
        b = ds.baro_ref
        baro += [(t, Baro(t, p, c, a), True) for t, p, c, a in zip(
            b.t, b.pressure_pa, b.temperature_c, b.asl_m, strict=True)]
        baro.sort(key=lambda x: x[0])
    return baro


def _feed_frames(slam, ds, frames, interlaced: bool, t_att, q_att, check_size=None) -> list:
    """Feed the attitudes, baro readings and frames in time order; the poses the SLAM gave.

    ``check_size(image, path)`` raises on a frame of another size than the camera's."""
    import cv2

    from nanoflie.core.errors import ScenarioError
    from nanoflie.core.messages import Attitude, CameraFrame, ImuSample

    baro = _baro_stream(ds)
    imu = ds.imu  # the raw IMU: the parallax gate and the IMU scale
    t_imu = imu.t if imu is not None else ()
    poses = []
    ia = ib = ii = 0
    for n, (stamp, path) in enumerate(frames):
        t = stamp * 1e-9
        while ia < len(t_att) and t_att[ia] <= t + 0.05:
            slam.feed_attitude(Attitude(float(t_att[ia]), q_att[ia], 0.0, 0.0, 0.0))
            ia += 1
        while ii < len(t_imu) and t_imu[ii] <= t + 0.05:
            slam.feed_imu(ImuSample(float(t_imu[ii]), imu.gyro_B_rad_s[ii], imu.acc_B_m_s2[ii]))
            ii += 1
        while ib < len(baro) and baro[ib][0] <= t:
            slam.feed_baro(baro[ib][1], reference=baro[ib][2])
            ib += 1
        image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if image is None:
            raise ScenarioError("cannot read the image", file=str(path))
        if check_size is not None:
            check_size(image, path)
        poses.extend(slam.feed_frame(CameraFrame(t, t, image, interlaced, n)))
        if n % 100 == 0:
            print(f"\rslam: frame {n + 1}/{len(frames)}, {len(poses)} poses, "
                  f"{slam.state}", end="", file=sys.stderr, flush=True)
    print(file=sys.stderr)
    return poses


def _write_results(out: Path, ds, poses: list, metrics: dict, frames: list,
                   min_coverage: float) -> dict:
    """Write estimate.tum, ground_truth.tum and the ATE into ``metrics`` (returned); with
    several segments the ATE pools the per-segment aligned errors (vislam_segments.py)."""
    import numpy as np

    from nanoflie.analysis.metrics import ate, scale_error_pct, to_jsonable
    from nanoflie.analysis.trajectory import Trajectory, write_tum
    from nanoflie.pose_sources.vislam_segments import (
        by_map,
        coverage,
        outcome_notes,
        pooled_ate,
        score_segments,
    )

    gt_traj = ds.groundtruth.traj if ds.groundtruth is not None else None
    summary = metrics["slam"]
    rows = score_segments(gt_traj, poses, summary.get("segments", []))
    metrics["segments"] = rows
    metrics["coverage"] = cov = coverage(frames, poses)
    metrics["estimator"]["notes"] = outcome_notes(metrics["estimator"], summary, cov,
                                                  min_coverage)
    metrics["estimator"]["segments"] = len(rows)
    metrics["estimator"]["new_maps"] = summary.get("new_maps", 0)

    if poses:
        est = Trajectory(np.array([p.t for p in poses]), np.array([p.p_BinW for p in poses]),
                         np.array([p.q_WtoB_wxyz for p in poses]))
        write_tum(out / "estimate.tum", est)
        if ds.groundtruth is not None:
            gt = ds.groundtruth.traj
            write_tum(out / "ground_truth.tum", gt)
            maps = score_segments(gt_traj, poses, by_map(summary.get("segments", [])))
            scored = [r for r in maps if "ate_se3" in r]
            if len(scored) > 1:
                metrics["maps"] = maps
                for align in ("se3", "sim3"):
                    metrics[f"ate_{align}"] = pooled_ate(maps, align)
                longest = max(scored, key=lambda r: r["poses"])
                metrics["scale_error_pct"] = longest["scale_error_pct"]
            else:
                for align in ("se3", "sim3"):
                    metrics[f"ate_{align}"] = ate(gt, est, align=align, max_dt=0.01)
                metrics["scale_error_pct"] = scale_error_pct(metrics["ate_sim3"]["scale"])
    (out / "metrics.json").write_text(json.dumps(to_jsonable(metrics), indent=2) + "\n")
    return metrics


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from nanoflie.analysis.dataset import first_frame_shape, load_euroc
    from nanoflie.core.errors import ScenarioError
    from nanoflie.core.geometry.camera_models import FovCamera
    from nanoflie.core.geometry.camera_yaml import check_image_size, load_camera_yaml
    from nanoflie.estimation.vislam.manager import VisualInertialSlam

    out = _check_arguments(args)
    ds = load_euroc(args.dataset)
    if ds.cam0 is None or len(ds.cam0) == 0:
        raise ScenarioError("the dataset has no cam0 frames", file=str(ds.root))
    camera = load_camera_yaml(args.camera) if args.camera else ds.camera()
    camera_file = args.camera or ds.camera_yaml
    check_image_size(camera, first_frame_shape(ds.cam0), camera_file, ds.cam0.paths[0])
    interlaced = isinstance(camera, FovCamera)
    sc = load_start_procedure(args, ds)
    method = _scale_method(args, ds, sc)
    kind = source_kind(camera)
    opts = _slam_options(ds, method, kind, args.pal_checks, sc, args.init_wait_s)
    slam = VisualInertialSlam(camera, opts, np.random.default_rng(args.seed))
    start_s = args.start_s
    if start_s is None:
        start_s = sc.pose_source.vislam.start_s if sc is not None else 0.0
    frames = [f for f in ds.cam0.frames if f[0] * 1e-9 >= start_s]  # as the online source
    if args.max_frames:
        frames = frames[: args.max_frames]
    start = _imu_standstill(slam, ds, frames[0][0] * 1e-9 if frames else 0.0)
    t_att, q_att = _attitudes(ds, start)
    t_feed, q_feed = (t_att, q_att) if opts.rotation == "prior" else ((), ())
    try:
        poses = _feed_frames(slam, ds, frames, interlaced, t_feed, q_feed,
                             lambda image, path: check_image_size(camera, image.shape,
                                                                  camera_file, path))
    finally:
        slam.close()
    out.mkdir(parents=True, exist_ok=True)
    outcome = slam.status(args.max_lost_s)
    if not outcome["initialised"] and start is not None and frames and not start.moving_between(
            ds.imu.t, frames[0][0] * 1e-9, frames[-1][0] * 1e-9):
        outcome["reason"] = NO_MOTION  # the documented outcome of a run that never moves
    metrics: dict = {"dataset": str(ds.root), "frames": len(frames), "poses": len(poses),
                     "missing_frames": ds.cam0.missing, "scale_method": method,
                     "camera_kind": kind,
                     "start_procedure": {"scenario": None if sc is None else sc.name,
                                         "start_s": start_s,
                                         "init_min_wait_s": opts.init.min_wait_s},
                     "estimator": _estimator_block(outcome, slam),
                     "imu_start": _imu_start_block(ds, start, t_att, q_att),
                     "slam": slam.summary()}
    metrics = _write_results(out, ds, poses, metrics, frames,
                             getattr(args, "min_coverage", 0.85))
    return _report(metrics, outcome, out)


def _imu_standstill(slam, ds, t_first: float):
    """The IMU's start-up standstill (None without one or without an IMU): the first map
    then needs motion the IMU saw, and a raw IMU's gyro bias is the standstill's last 0.5 s
    but one (its last holds the start of the motion: -0.5 deg/s on vislam_eval's lift).
    Only a standstill that has begun by the first frame gives the bias: a later one is the
    future to a SLAM running online (the start in motion fits the bias instead)."""
    if ds.imu is None:
        return None
    from nanoflie.estimation.vislam.imu_init import imu_start

    start = imu_start(ds.imu.t, ds.imu.gyro_B_rad_s, ds.imu.acc_B_m_s2)
    if start is not None:
        imu_t = ds.imu.t
        slam.motion_gate = lambda ta, tb: start.moving_between(imu_t, ta, tb)
        if ds.attitude is None and start.t0 <= t_first:  # a raw IMU (EuRoC, TUM-VI)
            # the standstill test passes a window that holds the first motion, so its last
            # 0.5 s may hold it too: the 0.5 s before that, where the standstill allows it
            end = start.t1 - 0.5 if start.t1 - start.t0 >= 1.0 else start.t1
            last = (imu_t >= end - 0.5) & (imu_t <= end)
            slam.gyro_bias_rad_s = ds.imu.gyro_B_rad_s[last].mean(axis=0)
    return start


def _check_arguments(args: argparse.Namespace) -> Path:
    """Every argument checked before the work starts; the output folder (returned)."""
    import math

    from nanoflie.core.config import check_out_dir, read_text_file
    from nanoflie.core.errors import ScenarioError

    for flag, value in (("--seed", args.seed), ("--max-frames", args.max_frames)):
        if value < 0:
            raise ScenarioError(f"must be a non-negative integer, got {value}", key=flag)
    for flag, value in (("--max-lost-s", args.max_lost_s),
                        ("--start-s", getattr(args, "start_s", None)),
                        ("--init-wait-s", getattr(args, "init_wait_s", None))):
        if value is not None and not (math.isfinite(value) and value >= 0):
            raise ScenarioError(f"must be a finite number >= 0, got {value}", key=flag)
    cover = getattr(args, "min_coverage", 0.85)
    if not (math.isfinite(cover) and 0.0 <= cover <= 1.0):
        raise ScenarioError(f"must be a fraction in [0, 1], got {cover}", key="--min-coverage")
    scenario = getattr(args, "scenario", None)
    if scenario not in (None, "none"):
        from nanoflie.scenario import load_scenario

        load_scenario(scenario)  # a name or a YAML path; a bad one is named now
    if args.camera:
        read_text_file(args.camera, "camera file")  # a binary or missing file, named now
    out = Path(args.out) if args.out else Path("runs") / f"slam-{Path(args.dataset).name}"
    dataset = Path(args.dataset)

    def same_run(folder: Path) -> bool:  # an earlier `slam` of the same dataset
        try:
            m = json.loads((folder / "metrics.json").read_text())
        except (OSError, ValueError):
            return False
        roots = {str(dataset), str(dataset / "mav0")}
        return isinstance(m, dict) and str(m.get("dataset")) in roots

    check_out_dir(out, force=getattr(args, "force", False), same_run=same_run)
    return out


def _estimator_block(outcome: dict, slam) -> dict:
    keys = ("status", "initialised", "lost_s", "reason", "t_initialised", "lost_total_s")
    block = {"name": slam.name, **{k: outcome[k] for k in keys if k in outcome}}
    block["rejected"] = slam.rejected()
    return block


def _report(metrics: dict, outcome: dict, out: Path) -> int:
    """Print the result; the outcome on stderr when not ``ok``; 1 when there is no pose."""
    se3 = metrics.get("ate_se3", {}).get("rmse_cm")
    sim3 = metrics.get("ate_sim3", {}).get("rmse_cm")
    n, frames = metrics["poses"], metrics["frames"]
    cov = metrics.get("coverage", {})
    segs = metrics.get("estimator", {}).get("segments", 0)
    print(f"{n} poses from {frames} frames ({100 * cov.get('span_frac', 0.0):.0f} % of the "
          f"span, {segs} segment{'s' if segs != 1 else ''}); ATE SE(3) {se3} cm, "
          f"Sim(3) {sim3} cm, scale error {metrics.get('scale_error_pct')} %; wrote {out}")
    if outcome["status"] != "ok":
        print(f"nanoflie slam: estimator {outcome['status']}: {outcome.get('reason', '')}",
              file=sys.stderr)
    for note in metrics.get("estimator", {}).get("notes", []):
        print(f"nanoflie slam: {note}", file=sys.stderr)
    if n == 0:
        print("nanoflie slam: no trajectory (0 poses); see estimator.status in "
              f"{out / 'metrics.json'}", file=sys.stderr)
        return 1
    return 0
