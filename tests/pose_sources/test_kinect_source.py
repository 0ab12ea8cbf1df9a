"""Kinect flight source: options, world preparation, scaled intrinsics and clutter gating."""

from __future__ import annotations

import numpy as np
import pytest

from nanoflie.core.config import from_dict
from nanoflie.core.errors import ScenarioError
from nanoflie.core.geometry.kinect_intrinsics import KINECT_V1
from nanoflie.core.messages import DepthFrame
from nanoflie.estimation.kinect.detector import Detector
from nanoflie.estimation.kinect.tracker import KinectTracker
from nanoflie.pose_sources.kinect import KinectFlightSource
from nanoflie.pose_sources.kinect_tracking import tracker_options
from nanoflie.pose_sources.kinect_world import track_position
from nanoflie.scenario import load_scenario
from nanoflie.scenario.kinect_source import KinectSourceOptions, scaled_intrinsics
from nanoflie.sim.sensors.kinect_noise import apply_kinect_noise

pytestmark = pytest.mark.unit


def _disk(z: np.ndarray, k, p_K: np.ndarray, r: float) -> np.ndarray:
    vv, uu = np.mgrid[0 : k.height, 0 : k.width]
    u, v, zc = k.project(p_K)
    out = z.copy()
    out[(uu - u) ** 2 + (vv - v) ** 2 <= (r * k.fx / zc) ** 2] = zc
    return out


def test_options_are_validated() -> None:
    with pytest.raises(ScenarioError, match="resolution"):
        from_dict(KinectSourceOptions, {"resolution": [600, 480]})
    with pytest.raises(ScenarioError, match="control 'filtered' needs mode"):
        from_dict(KinectSourceOptions, {"mode": "raw", "control": "filtered"})
    with pytest.raises(ScenarioError, match="increase"):
        from_dict(KinectSourceOptions, {"clutter": [{"track": [[1, 0, 0, 0], [0, 1, 1, 1]]}]})
    with pytest.raises(ScenarioError, match="wait_calibration_s"):
        sc = load_scenario("hover_kinect", ["mission.takeoff.wait_calibration_s=0.5"])
        from nanoflie.flight.sim import build_world

        _ctx_source(sc, build_world(sc, KinectFlightSource))


def _ctx_source(sc, world):
    from nanoflie.flight.sim import spawn_rngs
    from nanoflie.pose_sources.context import FlightContext
    from nanoflie.sim.crazyflie import SimCrazyflie

    rngs = spawn_rngs(0)
    v = SimCrazyflie(world, sc.vehicle, rngs)
    return KinectFlightSource(FlightContext(sc, world, v, rngs, v.truth_pose))


def test_track_interpolates_and_holds() -> None:
    track = ((1.0, 0.0, 0.0, 1.0), (3.0, 2.0, -2.0, 1.0))
    assert np.allclose(track_position(track, 0.0), [0, 0, 1])
    assert np.allclose(track_position(track, 2.0), [1, -1, 1])
    assert np.allclose(track_position(track, 9.0), [2, -2, 1])


def test_scaled_intrinsics_keep_the_field_of_view() -> None:
    o = from_dict(KinectSourceOptions, {"resolution": [320, 240]})
    k = scaled_intrinsics(o)
    assert (k.width, k.height) == (320, 240)
    assert k.fovy_deg == pytest.approx(KINECT_V1.fovy_deg)
    p = np.array([0.4, -0.3, 2.0])
    u, v, _ = KINECT_V1.project(p)
    u2, v2, _ = k.project(p)
    assert (u2, v2) == pytest.approx(((u + 0.5) / 2 - 0.5, (v + 0.5) / 2 - 0.5))
    # the tracker at half resolution still finds a 4 cm disk to 1 cm at 2 m
    rng = np.random.default_rng(3)
    opts = tracker_options(o)
    from dataclasses import replace

    noise = replace(o.noise, intrinsics=k, window_px=5)
    floor = np.full((240, 320), 2.5, np.float32)
    B = np.full((240, 320), 2.5, np.float32)
    res = Detector(opts.detector).detect(
        apply_kinect_noise(_disk(floor, k, p, 0.04), rng, noise), B
    )
    assert res.chosen is not None and np.linalg.norm(res.chosen.p_K - p) < 0.01


def test_extrinsic_from_the_mount() -> None:
    table = from_dict(KinectSourceOptions, {"mount": "table", "height_m": 0.8, "xy_m": [-3, 0]})
    T = tracker_options(table).T_KtoW_matrix
    assert np.allclose(T[:3, :3] @ [0, 0, 1], [1, 0, 0])  # optical axis along +x_W
    assert np.allclose(T[:3, 3], [-3, 0, 0.8])
    own = from_dict(KinectSourceOptions, {"extrinsic_from_mount": False})
    assert np.allclose(tracker_options(own).T_KtoW_matrix, own.tracker.T_KtoW_matrix)


def test_prepare_mjcf_adds_camera_marker_and_clutter() -> None:
    import mujoco

    from nanoflie.models.world import build_world

    sc = load_scenario("kinect_clutter", ["pose_source.kinect.marker.size_m=0.05"])
    root = build_world(sc.vehicle.model, sc.world.room)
    KinectFlightSource.prepare_mjcf(sc, root)
    m = mujoco.MjModel.from_xml_string(root.to_xml_string(), root.get_assets())
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "kinect") >= 0
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "cf/kinect_marker") >= 0
    assert m.nmocap == len(sc.pose_source.kinect.clutter) == 4


def test_filter_rejects_a_blob_the_raw_detector_takes() -> None:
    """Two candidates: a ball above the vehicle wins the raw selection, not the filter's gate."""
    rng = np.random.default_rng(4)
    o = from_dict(KinectSourceOptions, {"tracker": {"background": {"n_frames": 4}}})
    tr = KinectTracker(tracker_options(o))
    T_WtoK = np.linalg.inv(tr.T_KtoW)

    def to_K(p_W):
        return T_WtoK[:3, :3] @ p_W + T_WtoK[:3, 3]

    floor = np.full((480, 640), 2.5, np.float32)
    for i in range(4):
        tr.feed(DepthFrame(i / 30, i / 30 + 0.02, apply_kinect_noise(floor, rng)))
    p_W = np.array([0.1, 0.0, 1.0])
    for i in range(4, 24):
        out = tr.feed(
            DepthFrame(
                i / 30,
                i / 30 + 0.02,
                apply_kinect_noise(_disk(floor, KINECT_V1, to_K(p_W), 0.03), rng),
            )
        )
    ball = np.array([-0.25, 0.2, 1.3])
    z = _disk(_disk(floor, KINECT_V1, to_K(p_W), 0.03), KINECT_V1, to_K(ball), 0.03)
    raw, filt = tr.feed(DepthFrame(24 / 30, 24 / 30 + 0.02, apply_kinect_noise(z, rng)))
    assert len(tr.last_result.detections) == 2
    assert np.linalg.norm(raw.p_BinW - ball) < 0.02  # furthest from the background
    assert filt.valid and np.linalg.norm(filt.p_BinW - p_W) < 0.02
    assert out[1].valid


def test_filter_gate_is_the_chi2_quantile() -> None:
    from nanoflie.estimation.kinect.filter import PositionFilter
    from nanoflie.estimation.kinect.options import FilterOptions

    assert PositionFilter().gate == pytest.approx(16.2662, abs=1e-3)  # chi2(3) at 0.999
    assert PositionFilter(FilterOptions(gate_probability=0.5)).gate == pytest.approx(
        2.3660, abs=1e-3
    )


def test_range_sweep_only_steps_away_from_the_kinect() -> None:
    """kinect_range: goals from 1 m to 5 m on the optical axis, never a step towards the Kinect.

    A step towards it overshoots (about 0.3 m for 1 m under the thesis PID), which took the
    vehicle inside the 0.8 m minimum range; steps away overshoot harmlessly.
    """
    from nanoflie.sim.sensors.kinect import kinect_mount

    sc = load_scenario("kinect_range")
    o = sc.pose_source.kinect
    T_WtoK = np.linalg.inv(kinect_mount(o.mount, o.height_m, o.xy_m).T_KtoW)
    to = sc.mission.takeoff
    start = (sc.world.start_p[0], sc.world.start_p[1], to.height_m)
    goals = np.array([start, *(s.goal for s in sc.mission.segments)])
    p_K = goals @ T_WtoK[:3, :3].T + T_WtoK[:3, 3]
    assert np.allclose(p_K[:, :2], 0.0, atol=1e-6)  # on the optical axis
    depth = p_K[:, 2]
    assert depth[0] == pytest.approx(1.0) and depth[-1] == pytest.approx(5.0)
    assert np.all(np.diff(depth) > 0.0)
