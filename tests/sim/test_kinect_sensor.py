"""Kinect v1 sensor model: noise statistics, quantisation, shadows, validity, rendering."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nanoflie.core.errors import FrameError, ScenarioError
from nanoflie.sim.sensors.kinect import KINECT_V1, KinectRig, add_kinect, kinect_mount
from nanoflie.sim.sensors.kinect_noise import (
    apply_kinect_noise,
    from_uint16_mm,
    nguyen_axial_sigma_m,
    to_uint16_mm,
)
from nanoflie.sim.sensors.options import KinectNoiseOptions, KinectRigOptions

pytestmark = pytest.mark.unit

H, W = KINECT_V1.height, KINECT_V1.width
FB = KINECT_V1.fb_px_m
EXACT = KinectNoiseOptions(shift_sigma_px=0.0, noise_model="none")


def wall(z: float) -> np.ndarray:
    return np.full((H, W), z, np.float32)


def box_scene(z_front: float, z_back: float, u0: int, u1: int, v0: int = 180, v1: int = 300):
    z = wall(z_back)
    z[v0:v1, u0:u1] = z_front
    return z


@pytest.mark.parametrize("z0", [1.0, 2.0, 3.0])
def test_axial_std_follows_nguyen(z0: float) -> None:
    rng = np.random.default_rng(1)
    frames = np.stack([apply_kinect_noise(wall(z0), rng) for _ in range(4)])
    crop = frames[:, 60:420, 80:560]
    assert np.isfinite(crop).all()
    std = float(np.std(crop - z0))
    expected = float(nguyen_axial_sigma_m(z0))
    assert abs(std / expected - 1.0) < 0.2, (std, expected)
    assert abs(float(np.mean(crop)) - z0) < 0.2 * expected  # unbiased


def test_constant_disparity_noise_is_simkinect_sigma() -> None:
    rng = np.random.default_rng(2)
    opts = KinectNoiseOptions(noise_model="constant", shift_sigma_px=0.0)
    z = apply_kinect_noise(wall(2.0), rng, opts)[60:420, 80:560]
    d_std = float(np.std(FB / z))
    expected = np.sqrt((1 / 6) ** 2 + (1 / 8) ** 2 / 12)  # noise plus quantisation
    assert abs(d_std / expected - 1.0) < 0.1


def test_quantisation_step_at_2m() -> None:
    rng = np.random.default_rng(3)
    z = apply_kinect_noise(wall(2.0), rng)
    levels = np.unique(z[np.isfinite(z)])
    levels = levels[np.abs(levels - 2.0) < 0.02]
    steps = np.diff(levels)
    assert len(steps) >= 2
    assert np.allclose(steps, 11.5e-3, rtol=0.05), steps
    assert np.allclose(steps, KINECT_V1.depth_step_m(levels[:-1]), rtol=0.02)


def _hole_widths(z: np.ndarray, rows: slice, u_left: int, u_right: int) -> tuple[list, list]:
    left, right = [], []
    for row in z[rows]:
        bad = ~np.isfinite(row)
        left.append(int(bad[u_left - 40 : u_left].sum()))
        right.append(int(bad[u_right : u_right + 40].sum()))
    return left, right


@pytest.mark.parametrize("z_front,z_back", [(1.5, 3.0), (1.0, 2.0), (2.0, 3.5)])
def test_projector_shadow_width_and_side(z_front: float, z_back: float) -> None:
    expected = FB * (1 / z_front - 1 / z_back)
    z = box_scene(z_front, z_back, 300, 400)
    exact = apply_kinect_noise(z, np.random.default_rng(0), EXACT)
    left, right = _hole_widths(exact, slice(200, 280), 300, 400)
    assert all(abs(w - expected) <= 2 for w in left), (left[:5], expected)
    assert max(right) == 0  # the projector is to the right: no shadow on that side
    noisy = apply_kinect_noise(z, np.random.default_rng(0))
    left, right = _hole_widths(noisy, slice(200, 280), 300, 400)
    assert abs(np.median(left) - expected) <= 2, (np.median(left), expected)
    assert np.median(right) <= 2  # only ragged edge pixels


def test_projector_on_the_left_mirrors_the_shadow() -> None:
    z = box_scene(1.5, 3.0, 300, 400)
    opts = KinectNoiseOptions(shift_sigma_px=0.0, noise_model="none", projector_x_m=-0.075)
    left, right = _hole_widths(apply_kinect_noise(z, np.random.default_rng(0), opts),
                               slice(200, 280), 300, 400)
    assert max(left) == 0
    assert abs(np.median(right) - FB * (1 / 1.5 - 1 / 3.0)) <= 2


@pytest.mark.parametrize("width_px,expect_valid", [(4, False), (8, False), (14, True), (30, True)])
def test_thin_structures_drop_out(width_px: int, expect_valid: bool) -> None:
    z = box_scene(1.5, 3.0, 320, 320 + width_px, 100, 380)
    out = apply_kinect_noise(z, np.random.default_rng(4))
    centre = out[150:330, 320 + width_px // 2]
    valid_frac = float(np.isfinite(centre).mean())
    if expect_valid:
        assert valid_frac > 0.95
        assert np.nanmax(np.abs(centre - 1.5)) < 0.05
    else:
        assert valid_frac < 0.05


@pytest.mark.parametrize("z0,valid", [(0.6, False), (0.79, False), (0.85, True), (3.9, True),
                                      (4.2, False), (8.0, False)])
def test_range_limits(z0: float, valid: bool) -> None:
    out = apply_kinect_noise(wall(z0), np.random.default_rng(5))[40:440, 40:600]
    assert (np.isfinite(out).mean() > 0.99) if valid else (not np.isfinite(out).any())


def test_invalid_input_stays_invalid_and_bad_shape_raises() -> None:
    z = wall(2.0)
    z[100:200, 100:200] = np.nan
    z[300:400, 100:200] = np.inf
    z[300:400, 400:500] = 0.0
    out = apply_kinect_noise(z, np.random.default_rng(6))
    for sl in [(slice(100, 200), slice(100, 200)), (slice(300, 400), slice(100, 200)),
               (slice(300, 400), slice(400, 500))]:
        assert not np.isfinite(out[sl]).any()
    assert np.isfinite(out[20:80, 300:600]).all()
    with pytest.raises(FrameError, match="640"):
        apply_kinect_noise(np.ones((240, 320), np.float32), np.random.default_rng(0))


def test_same_seed_same_frame_and_ir_interference_flag() -> None:
    z = box_scene(1.5, 3.0, 300, 400)
    a = apply_kinect_noise(z, np.random.default_rng(7))
    b = apply_kinect_noise(z, np.random.default_rng(7))
    assert np.array_equal(a, b, equal_nan=True)
    assert a.dtype == np.float32
    clean = np.isfinite(apply_kinect_noise(wall(2.0), np.random.default_rng(8))).mean()
    ir = KinectNoiseOptions(mocap_ir_interference=True, ir_blobs_per_frame=20.0)
    dirty = np.isfinite(apply_kinect_noise(wall(2.0), np.random.default_rng(8), ir)).mean()
    assert clean > 0.995
    assert dirty < clean - 0.01


def test_options_validation() -> None:
    with pytest.raises(ScenarioError, match="odd"):
        KinectNoiseOptions(window_px=8)
    with pytest.raises(ScenarioError, match="mount"):
        kinect_mount("wall")  # type: ignore[arg-type]


@settings(max_examples=30, deadline=None)
@given(st.lists(st.one_of(st.floats(0.0005, 60.0), st.just(float("nan")), st.just(float("inf")),
                          st.just(0.0), st.floats(-5.0, -0.001)), min_size=1, max_size=64))
def test_uint16_round_trip(values: list[float]) -> None:
    z = np.asarray(values, np.float32).reshape(1, -1)
    mm = to_uint16_mm(z)
    assert mm.dtype == np.uint16
    back = from_uint16_mm(mm)
    ok = np.isfinite(z) & (z > 0) & (mm > 0)
    assert np.all(mm[~(np.isfinite(z) & (z > 0))] == 0)
    assert np.all(np.abs(back[ok] - z[ok]) <= 0.5e-3 + 1e-6 * z[ok])
    assert np.all(np.isnan(back[mm == 0]))


@settings(max_examples=50, deadline=None)
@given(st.floats(0, 639), st.floats(0, 479), st.floats(0.5, 5.0))
def test_backproject_project_round_trip(u: float, v: float, z: float) -> None:
    p = KINECT_V1.backproject(u, v, z)
    u2, v2, z2 = KINECT_V1.project(p)
    assert np.allclose([u2, v2, z2], [u, v, z], atol=1e-9)


# ---------------------------------------------------------------------------- rendering


def _scene(mount: str) -> tuple[object, object]:
    from dm_control import mjcf  # after nanoflie has chosen the EGL backend

    root = mjcf.RootElement()
    root.visual.quality.shadowsize = 0
    root.worldbody.add("geom", type="plane", size=[6, 6, 0.1], pos=[0, 0, 0])
    root.worldbody.add("geom", name="box", type="box", size=[0.1, 0.15, 0.2], pos=[0.3, 0.4, 0.2])
    root.worldbody.add("geom", name="wall", type="box", size=[0.05, 6, 3], pos=[2.05, 0, 0])
    m = add_kinect(root, mount)
    return root, m


@pytest.mark.parametrize("mount", ["ceiling", "table"])
def test_render_matches_known_geometry(mount: str) -> None:
    import mujoco

    root, m = _scene(mount)
    model = mujoco.MjModel.from_xml_string(root.to_xml_string())
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    rig = KinectRig(model, "kinect", KinectRigOptions(add_noise=False))
    assert np.allclose(rig.T_KtoW(data), m.T_KtoW, atol=1e-9)
    z = rig.render_true(data)
    frame = rig.render(data)
    assert frame.depth_m.shape == (480, 640) and frame.depth_m.dtype == np.float32
    assert frame.t_receive == pytest.approx(frame.t_capture + rig.opts.latency_s)
    T = m.T_KtoW
    k = KINECT_V1
    if mount == "ceiling":
        # planar depth: the floor reads 2.5 m in every corner, not the longer ray length
        for v, u in [(5, 5), (5, 634), (474, 5), (474, 634)]:
            assert z[v, u] == pytest.approx(2.5, abs=2e-3)
        # box top (z = 0.4 m in W) at depth 2.1 m, centred on the projection of (0.3, 0.4)
        p_K = np.linalg.inv(T) @ np.array([0.3, 0.4, 0.4, 1.0])
        uc, vc, zc = k.project(p_K[:3])
        assert zc == pytest.approx(2.1)
        top = np.abs(z - 2.1) < 2e-3
        vs, us = np.nonzero(top)
        assert us.mean() == pytest.approx(uc, abs=0.6) and vs.mean() == pytest.approx(vc, abs=0.6)
        assert us.max() - us.min() + 1 == pytest.approx(0.2 * k.fx / 2.1, abs=1.5)
        assert vs.max() - vs.min() + 1 == pytest.approx(0.3 * k.fy / 2.1, abs=1.5)
    else:
        # the wall face at x = 2.0 m, 3.0 m ahead of the Kinect at x = -1.0: constant depth
        assert z[20, 600] == pytest.approx(3.0, abs=3e-3)
        assert z[20, 20] == pytest.approx(3.0, abs=3e-3)
    # back-projecting every pixel and mapping to W puts them on the modelled surfaces
    vs, us = np.mgrid[0:480:7, 0:640:7]
    p_K = k.backproject(us, vs, z[vs, us]).reshape(-1, 3)
    p_W = p_K @ T[:3, :3].T + T[:3, 3]
    on_floor = np.abs(p_W[:, 2]) < 3e-3
    on_box_top = (np.abs(p_W[:, 2] - 0.4) < 3e-3) & (np.abs(p_W[:, 0] - 0.3) <= 0.101)
    on_box_side = (np.abs(np.abs(p_W[:, 0] - 0.3) - 0.1) < 3e-3) | (
        np.abs(np.abs(p_W[:, 1] - 0.4) - 0.15) < 3e-3)
    on_wall = np.abs(p_W[:, 0] - 2.0) < 3e-3
    assert np.mean(on_floor | on_box_top | on_box_side | on_wall) > 0.99


def test_rig_rejects_wrong_camera() -> None:
    import mujoco
    from dm_control import mjcf

    root = mjcf.RootElement()
    root.worldbody.add("camera", name="plain", pos=[0, 0, 2])
    model = mujoco.MjModel.from_xml_string(root.to_xml_string())
    with pytest.raises(ScenarioError, match="fovy"):
        KinectRig(model, "plain", KinectRigOptions(add_noise=False))
    with pytest.raises(ScenarioError, match="no camera"):
        KinectRig(model, "kinect", KinectRigOptions(add_noise=False))


def test_axial_std_against_depth_fits_nguyen() -> None:
    """Measured std over 0.9..3.9 m: each within 15 %, and a fit of a + b (z - 0.4)^2 finds b."""
    rng = np.random.default_rng(21)
    depths = np.array([0.9, 1.4, 1.9, 2.4, 2.9, 3.4, 3.9])
    stds = []
    for z0 in depths:
        frames = np.stack([apply_kinect_noise(wall(z0), rng)[60:420, 80:560] for _ in range(3)])
        assert np.isfinite(frames).all()
        stds.append(float(np.std(frames - z0)))
    stds = np.array(stds)
    expected = nguyen_axial_sigma_m(depths)
    assert np.all(np.abs(stds / expected - 1.0) < 0.15), stds / expected
    assert np.all(np.diff(stds) > 0)  # grows with depth
    design = np.stack([np.ones_like(depths), (depths - 0.4) ** 2], 1)
    (a, b), *_ = np.linalg.lstsq(design, stds, rcond=None)
    assert abs(b / 0.0019 - 1.0) < 0.1 and abs(a - 0.0012) < 0.0006, (a, b)


def _pillar_world():
    """A table Kinect facing a wall 3.0 m away, a floor-to-ceiling pillar 1.5 m away."""
    from dm_control import mjcf

    root = mjcf.RootElement()
    root.visual.quality.shadowsize = 0
    root.worldbody.add("geom", type="plane", size=[6, 6, 0.1])
    root.worldbody.add("geom", name="wall", type="box", size=[0.05, 6, 3], pos=[2.05, 0, 0])
    root.worldbody.add("geom", name="pillar", type="box", size=[0.05, 0.1, 3],
                       pos=[0.55, 0.0, 0.0])
    add_kinect(root, "table")
    return root


def test_rendered_depth_edges_cast_projector_shadows() -> None:
    """Holes f b (1/z_front - 1/z_back) wide on the pillar's -u side, none on its +u side."""
    import mujoco

    root = _pillar_world()
    model = mujoco.MjModel.from_xml_string(root.to_xml_string())
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    rig = KinectRig(model, "kinect", KinectRigOptions(), np.random.default_rng(5))
    truth = rig.render_true(data)
    noisy = rig.render(data).depth_m
    rig.close()
    rows = slice(150, 330)
    front = np.abs(truth[rows] - 1.5) < 1e-3
    u_left = int(np.median(np.argmax(front, axis=1)))  # first pillar column
    u_right = int(np.median(front.shape[1] - np.argmax(front[:, ::-1], axis=1)))
    assert 40 < u_left < u_right < 600 and np.all(np.abs(truth[rows, u_left - 60] - 3.0) < 2e-3)
    expected = FB * (1 / 1.5 - 1 / 3.0)  # 14.4 px
    left, right = _hole_widths(noisy, rows, u_left, u_right)
    assert abs(np.median(left) - expected) <= 2, (np.median(left), expected)
    assert np.median(right) <= 2
    assert np.isfinite(noisy[rows, u_left + 10 : u_right - 10]).mean() > 0.95  # the pillar
    assert np.isfinite(noisy[rows, u_right + 10 : u_right + 60]).mean() > 0.95  # lit wall


def test_render_matches_mujoco_renderer_and_raw_path_matches_apply() -> None:
    """The lean depth view (culled, float32) equals mujoco.Renderer's; the raw-buffer noise
    path of KinectRig.render equals apply_kinect_noise on the metric render."""
    import mujoco

    root = _pillar_world()
    model = mujoco.MjModel.from_xml_string(root.to_xml_string())
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    rig = KinectRig(model, "kinect", KinectRigOptions(), np.random.default_rng(1))
    reference = mujoco.Renderer(model, H, W)
    reference.enable_depth_rendering()
    reference.update_scene(data, camera="kinect")
    expected = reference.render()
    reference.close()
    truth = rig.render_true(data)
    assert rig._view.culled_last >= 1  # the housing behind the camera
    assert np.max(np.abs(truth - expected)) < 1e-5
    via_raw = rig.render(data).depth_m
    rig.close()
    via_apply = apply_kinect_noise(truth, np.random.default_rng(1))
    same_valid = np.isfinite(via_raw) == np.isfinite(via_apply)
    assert same_valid.mean() > 0.999
    both = np.isfinite(via_raw) & np.isfinite(via_apply)
    assert np.mean(via_raw[both] == via_apply[both]) > 0.99


def test_coarser_depth_meshes_keep_the_vehicle_outline() -> None:
    """The depth view's own tessellation (depth_tessellation) moves curved outlines by under
    ~1/4 px: against mujoco.Renderer with the model's meshes, only outline pixels differ."""
    import mujoco
    from dm_control import mjcf

    from nanoflie.models.vehicle import build_vehicle
    from nanoflie.sim.sensors.kinect import depth_tessellation

    root = mjcf.RootElement()
    root.worldbody.add("geom", type="plane", size=[3, 3, 0.1])
    root.worldbody.attach(build_vehicle("crazyflie1_camera")).add("freejoint")
    add_kinect(root, "ceiling", height=1.0)  # the vehicle 1 m below: about 50 px across
    model = mujoco.MjModel.from_xml_string(root.to_xml_string(), root.get_assets())
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    slices, stacks, quads = depth_tessellation(model)
    q = model.vis.quality
    assert slices < q.numslices and stacks < q.numstacks and quads == 1
    rig = KinectRig(model, "kinect", KinectRigOptions(add_noise=False))
    reference = mujoco.Renderer(model, H, W)
    reference.enable_depth_rendering()
    reference.update_scene(data, camera="kinect")
    expected = reference.render()
    reference.close()
    z = rig.render_true(data)
    rig.close()
    vehicle = expected < 0.99  # the floor reads 1.0 m
    assert vehicle.sum() > 500
    differ = np.abs(z - expected) > 1e-3
    assert differ.sum() < 0.03 * vehicle.sum(), (differ.sum(), vehicle.sum())
    # every differing pixel lies on an outline: it has a neighbour of another depth
    edge = cv2_edge(expected)
    assert np.all(edge[differ])


def cv2_edge(z: np.ndarray, step_m: float = 2e-3) -> np.ndarray:
    import cv2

    spread = cv2.dilate(z, np.ones((3, 3), np.uint8)) - cv2.erode(z, np.ones((3, 3), np.uint8))
    return spread > step_m
