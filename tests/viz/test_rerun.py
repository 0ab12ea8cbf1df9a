"""Contract: a flight recorded with ``--rerun`` loads back with the rerun SDK, entity by entity.

The recording is read back with ``rerun.chunk.RrdReader`` (the SDK's own loader); rows per
entity are counted and compared with what the flight logged. Source products (VI-SLAM frames,
Kinect depth and detections) are fed through ``on_event`` as a source's ``ctx.emit`` would.
"""

from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

pytestmark = pytest.mark.system

rr = pytest.importorskip("rerun")

from rerun.chunk import RrdReader  # noqa: E402

from nanoflie.commands.cli import main  # noqa: E402
from nanoflie.core.messages import Baro, CameraFrame  # noqa: E402
from nanoflie.estimation.kinect.detector import Detection, DetectionResult  # noqa: E402
from nanoflie.flight.sim import fly  # noqa: E402
from nanoflie.scenario import load_scenario  # noqa: E402
from nanoflie.viz.rerun_log import RerunOptions, rerun_observer  # noqa: E402

SHORT_HOVER = [
    "mission.takeoff.settle_s=1.0",
    "mission.segments=[{goal: [0.0, 0.0, 1.0], duration_s: 1.5, record: hover}]",
]
STATIC = {
    "/world",
    "/world/room",
    "/world/room/flight_space",
    "/world/room/pieces",
    "/world/vehicle/body",
}


def rows_by_entity(path) -> dict[str, int]:
    store = RrdReader(path).stream().collect()
    rows: dict[str, int] = {}
    for chunk in store.stream().to_chunks():
        key = str(chunk.entity_path)
        rows[key] = rows.get(key, 0) + chunk.num_rows
    assert set(store.schema().entity_paths()) >= set(rows) - {"/__properties"}
    return rows


def test_hover_recording_loads_back_with_every_entity(tmp_path):
    sc = load_scenario("hover_mocap", SHORT_HOVER)
    path = tmp_path / "hover.rrd"
    result = fly(sc, seed=0, observers=[rerun_observer(sc, 0, path=path)])
    rows = rows_by_entity(path)
    assert STATIC <= set(rows)
    n_log = len(result.log.t)
    assert rows["/world/vehicle"] == n_log
    assert rows["/thrust"] == n_log and rows["/battery/vbat"] == n_log
    n_terms = len(result.log.terms_t)
    assert n_terms > 0
    for axis in "xyz":
        for kind in "pid":
            assert rows[f"/pid/{axis}/{kind}"] == n_terms
    n_sp = int(round(sc.duration_s * sc.controller.setpoint_hz))
    for name in ("roll", "pitch", "yawrate", "thrust"):
        assert abs(rows[f"/setpoint/{name}"] - n_sp) <= 1
    flushes = int(sc.duration_s / RerunOptions().flush_s)
    assert rows["/world/trajectory/gt"] >= flushes
    assert rows["/world/trajectory/estimate"] >= flushes
    assert rows["/world/goal"] >= 2  # the take-off ramp, then the hover goal


def test_cli_rerun_flag_writes_a_recording(tmp_path):
    rrd = tmp_path / "cli.rrd"
    args = [
        "fly",
        "hover_mocap",
        "--out",
        str(tmp_path / "run"),
        "--no-figures",
        "--quiet",
        "--duration",
        "1.0",
        "--rerun",
        str(rrd),
    ]
    assert main(args) == 0
    rows = rows_by_entity(rrd)
    assert rows["/world/vehicle"] == 100  # 1 s of the 100 Hz log


def kinect_world() -> SimpleNamespace:
    """A compiled MuJoCo scene with a ceiling Kinect, shaped like ``sim.world.World``."""
    import mujoco
    from dm_control import mjcf

    from nanoflie.sim.sensors.kinect import add_kinect

    root = mjcf.RootElement()
    root.worldbody.add("geom", type="plane", size=[2, 2, 0.1])
    mount = add_kinect(root, "ceiling")
    model = mujoco.MjModel.from_xml_string(root.to_xml_string(), root.get_assets())
    return SimpleNamespace(model=model, data=mujoco.MjData(model), mount=mount)


def test_source_products_land_under_camera_and_kinect(tmp_path):
    sc = load_scenario("hover_mocap")
    path = tmp_path / "events.rrd"
    obs = rerun_observer(sc, 3, path=path, options=RerunOptions(depth_every=2))
    obs.start(SimpleNamespace(world=kinect_world()))
    rng = np.random.default_rng(7)
    image = rng.integers(0, 255, (576, 720), dtype=np.uint8)
    feats = rng.uniform(0, 576, (40, 2))
    matches = np.concatenate([feats[:20], feats[:20] + 2.0], axis=1)
    mask = np.zeros(20, bool)
    mask[::2] = True
    cam = {"fx": 300.0, "fy": 300.0, "cx": 360.0, "cy": 288.0, "width": 720, "height": 576}
    for k in range(3):
        raw = {"image": image} if k == 0 else {"frame": CameraFrame(0.04 * k, 0.04 * k, image)}
        obs.on_event(
            "vislam",
            0.04 * k,
            {
                **raw,
                "preprocessed": image[::2, ::2],
                "features": feats if k == 0 else SimpleNamespace(uv=feats),
                "matches": matches,
                "inliers": mask,
                "camera": cam,
                "timing": {"fast": 2.0 + k, "match": 3.0, "ransac": 1.5},
                "keyframes": [(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))],
                "landmarks": rng.normal(size=(30, 3)),
            },
        )
    depth = rng.uniform(0.8, 4.0, (480, 640)).astype(np.float32)
    depth[:10] = np.nan
    det = Detection(320.0, 240.0, 8.0, 2.1, 0.3, np.array([0.0, 0.0, 2.1]), 0.03, True)
    rejected = replace(det, u=100.0, accepted=False)
    res = DetectionResult([det], [rejected], det, np.zeros((480, 640), np.uint8))
    overlay = np.zeros((480, 640, 3), np.uint8)
    for k in range(4):
        dets = [det] if k == 0 else res
        obs.on_event("kinect", 0.033 * k, {"depth": depth, "detections": dets, "overlay": overlay})
    obs.on_telemetry(Baro(0.1, 101300.0, 20.0, 0.42))
    obs.on_telemetry(Baro(0.2, 101299.0, 20.0, 0.43))
    obs.finish(None)
    rows = rows_by_entity(path)
    for entity in (
        "/camera/pal/raw",
        "/camera/pal/preprocessed",
        "/camera/pal/preprocessed/features",
        "/camera/pal/preprocessed/matches",
        "/camera/pal/preprocessed/inliers",
        "/world/vislam/landmarks",
    ):
        assert rows[entity] == 3, entity
    assert rows["/world/vislam/keyframes/0"] >= 3
    for stage in ("fast", "match", "ransac"):
        assert rows[f"/slam/timing/{stage}"] == 3
    for entity in ("/kinect/depth", "/kinect/depth/detections", "/kinect/overlay"):
        assert rows[entity] == 2, entity  # every 2nd frame
    assert rows["/baro/altitude"] == 2
    assert rows["/world/kinect/frustum"] == 2  # its pose and its pinhole, static
    store = RrdReader(path).stream().collect()
    col = store.schema().column_for("/world/kinect/frustum", "Transform3D:translation")
    assert col is not None


def test_rerun_observer_needs_a_sink():
    with pytest.raises(ValueError, match="path"):
        rerun_observer(load_scenario("hover_mocap"), 0)
