"""Tests of the MJCF models: names, masses, geometry, contact, hover, textures and renders."""

# ruff: noqa: I001  (nanoflie must be imported before mujoco: it selects MUJOCO_GL=egl)
from __future__ import annotations

import functools
import itertools
import os
from pathlib import Path

import nanoflie  # noqa: F401  (sets MUJOCO_GL=egl before mujoco is imported)
import cv2
import mujoco
import numpy as np
import pytest
from dm_control import mjcf

from nanoflie.core.constants import GRAVITY_M_S2
from nanoflie.models.rooms import ROOMS, build_room, room_bounds
from nanoflie.models.specs import VEHICLES, vehicle_spec
from nanoflie.models.vehicle import build_vehicle
from nanoflie.models.world import (
    build_world,
    look_at_xyaxes,
    vehicle_body_name,
    vehicle_rest_height,
)
from nanoflie.models.specs import MOTOR_SPIN, YAW_TORQUE_PER_THRUST_M
from nanoflie.models.textures import TextureRecipe, generate_rgb, texture_png

pytestmark = pytest.mark.unit

COMBOS = list(itertools.product(VEHICLES, ROOMS))
PREVIEW_DIR = Path(os.environ.get("NANOFLIE_MODELS_PREVIEW", "/tmp/models_preview"))


@functools.cache
def _model(vehicle: str, room: str, start=(0.0, 0.0, 0.0), yaw: float = 0.0) -> mujoco.MjModel:
    root = build_world(vehicle, room, start_pos=start, start_yaw_rad=yaw)
    return mujoco.MjModel.from_xml_string(root.to_xml_string(), root.get_assets())


def _name(m: mujoco.MjModel, obj: mujoco.mjtObj, i: int) -> str:
    return mujoco.mj_id2name(m, obj, i)


def _R_BtoW(d: mujoco.MjData, body: int) -> np.ndarray:
    return d.xmat[body].reshape(3, 3)


def test_unknown_names_raise_with_the_allowed_names():
    with pytest.raises(ValueError, match="crazyflie21"):
        build_vehicle("crazyflie3")
    with pytest.raises(ValueError, match="mocap_lab"):
        build_room("garage")
    with pytest.raises(ValueError, match="office"):
        room_bounds("garage")
    with pytest.raises(ValueError, match="crazyflie1_camera"):
        build_world("tello", "office")


@pytest.mark.parametrize("vehicle,room", COMBOS)
def test_world_compiles_both_ways_with_required_names(vehicle, room):
    m = _model(vehicle, room)
    physics = mjcf.Physics.from_mjcf_model(build_world(vehicle, room))
    assert physics.model.nbody == m.nbody
    body = m.body(vehicle_body_name())
    assert m.jnt_type[m.body_jntadr[body.id]] == mujoco.mjtJoint.mjJNT_FREE
    for site in ("cf/imu", "cf/rotor1", "cf/rotor2", "cf/rotor3", "cf/rotor4"):
        m.site(site)
    for cam in ("cf/pal", "chase", "overview"):
        m.camera(cam)
    assert m.opt.timestep == pytest.approx(0.002)
    assert m.opt.gravity[2] == pytest.approx(-GRAVITY_M_S2, rel=1e-12)
    assert m.vis.quality.shadowsize == 0
    assert (m.vis.global_.offwidth, m.vis.global_.offheight) == (1600, 1200)
    assert m.nlight >= 2 and not m.light_castshadow.any()


@pytest.mark.parametrize("vehicle", VEHICLES)
def test_mass_and_inertia_match_the_spec(vehicle):
    m = _model(vehicle, "mocap_lab")
    spec = vehicle_spec(vehicle)
    body = m.body(vehicle_body_name()).id
    assert m.body_subtreemass[body] == pytest.approx(spec.mass_kg, rel=1e-9)
    base = m.body("cf/base").id
    np.testing.assert_allclose(m.body_inertia[base], spec.inertia_kg_m2, rtol=1e-9)
    np.testing.assert_allclose(m.body_iquat[base], [1, 0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(m.body_ipos[base], 0.0, atol=1e-12)
    # Visual geoms carry no mass and never collide.
    vis = (m.geom_bodyid == base) & (m.geom_contype == 0)
    assert vis.sum() > 30
    assert not m.geom_conaffinity[vis].any()


@pytest.mark.parametrize("vehicle", VEHICLES)
@pytest.mark.parametrize("yaw", [0.0, 0.9])
def test_rotor_sites_follow_the_firmware_x_numbering(vehicle, yaw):
    m = _model(vehicle, "mocap_lab", (0.5, -0.3, 0.0), yaw)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    spec = vehicle_spec(vehicle)
    body = m.body(vehicle_body_name()).id
    R_BtoW = _R_BtoW(d, body)
    signs = {1: (1, -1), 2: (-1, -1), 3: (-1, 1), 4: (1, 1)}  # M1 front-right ... M4 front-left
    for i, (sx, sy) in signs.items():
        p_RinB = R_BtoW.T @ (d.site_xpos[m.site(f"cf/rotor{i}").id] - d.xpos[body])
        assert np.sign(p_RinB[:2]).tolist() == [sx, sy]
        assert np.hypot(*p_RinB[:2]) == pytest.approx(spec.arm_m, abs=1e-9)
        assert abs(abs(p_RinB[0]) - abs(p_RinB[1])) < 1e-9  # 45 deg
        assert p_RinB[2] == pytest.approx(spec.rotor_z_m)
    np.testing.assert_allclose(d.site_xpos[m.site("cf/imu").id], d.xpos[body], atol=1e-12)
    assert R_BtoW[:, 0] == pytest.approx([np.cos(yaw), np.sin(yaw), 0.0], abs=1e-9)
    np.testing.assert_allclose(d.xpos[body], [0.5, -0.3, vehicle_rest_height(vehicle)], atol=1e-12)


@pytest.mark.parametrize("vehicle", VEHICLES)
def test_sensors_and_thrust_actuators(vehicle):
    m = _model(vehicle, "office")
    imu = m.site("cf/imu").id
    assert m.sensor("cf/gyro").type == mujoco.mjtSensor.mjSENS_GYRO
    assert m.sensor("cf/accel").type == mujoco.mjtSensor.mjSENS_ACCELEROMETER
    assert m.sensor("cf/gyro").objid == imu and m.sensor("cf/accel").objid == imu
    for i in range(1, 5):
        act = m.actuator(f"cf/thrust{i}")
        assert act.trntype == mujoco.mjtTrn.mjTRN_SITE
        assert act.trnid[0] == m.site(f"cf/rotor{i}").id
        # thrust along the rotor axis; yaw: the rotor's reaction torque (opposite its spin)
        np.testing.assert_array_equal(act.gear[:5], [0, 0, 1, 0, 0])
        assert act.gear[5] == pytest.approx(-MOTOR_SPIN[i - 1] * YAW_TORQUE_PER_THRUST_M)
        np.testing.assert_allclose(act.ctrlrange, [0.0, 0.3])
        assert m.actuator_ctrllimited[act.id]


@pytest.mark.parametrize("vehicle", VEHICLES)
def test_pal_camera_looks_along_body_x(vehicle):
    yaw = -0.6
    m = _model(vehicle, "mocap_lab", (0.0, 0.0, 1.0), yaw)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    cam = m.camera("cf/pal").id
    R_CtoW = d.cam_xmat[cam].reshape(3, 3)  # columns: camera x (right), y (up), z (backwards)
    R_BtoW = _R_BtoW(d, m.body(vehicle_body_name()).id)
    np.testing.assert_allclose(-R_CtoW[:, 2], R_BtoW[:, 0], atol=1e-9)  # optical axis = +X_B
    np.testing.assert_allclose(R_CtoW[:, 0], -R_BtoW[:, 1], atol=1e-9)  # image right = -Y_B
    np.testing.assert_allclose(R_CtoW[:, 1], R_BtoW[:, 2], atol=1e-9)  # image up = +Z_B
    assert 100.0 <= m.cam_fovy[cam] <= 130.0


@pytest.mark.parametrize("room", ROOMS)
def test_room_bounds_contain_start_and_hover_point(room):
    lo, hi = room_bounds(room)
    for v in VEHICLES:
        m = _model(v, room)
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        p = d.xpos[m.body(vehicle_body_name()).id]
        assert np.all(lo <= p) and np.all(p <= hi)
    assert np.all(lo < [0, 0, 1]) and np.all(np.array([0, 0, 1]) < hi)
    assert np.all(hi - lo > 2.5)


@pytest.mark.parametrize("room,clear_m", [("mocap_lab", 1.5), ("office", 0.6)])
def test_free_space_around_the_hover_point(room, clear_m):
    """No colliding geom within clear_m (x and y) of (0, 0, 1), between 5 cm and 2 m."""
    m = _model("crazyflie21", room)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    world = m.geom_bodyid == 0
    for g in np.flatnonzero(world & (m.geom_contype > 0)):
        if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE:
            continue
        x, y, z = d.geom_xpos[g]
        # Axis-aligned extent of the box, from its rotation and half sizes.
        half_W = np.abs(d.geom_xmat[g].reshape(3, 3)) @ m.geom_size[g]
        if z - half_W[2] > 2.0 or z + half_W[2] < 0.05:  # above the flight volume or flat
            continue
        gap_x, gap_y = abs(x) - half_W[0], abs(y) - half_W[1]
        assert max(gap_x, gap_y) >= clear_m, _name(m, mujoco.mjtObj.mjOBJ_GEOM, g)


@pytest.mark.parametrize("vehicle", VEHICLES)
def test_dropped_vehicle_comes_to_rest_upright(vehicle):
    m = _model(vehicle, "mocap_lab", (0.2, 0.1, 0.3))
    d = mujoco.MjData(m)
    body = m.body(vehicle_body_name()).id
    for _ in range(int(2.0 / m.opt.timestep)):
        mujoco.mj_step(m, d)
    assert d.xpos[body][2] == pytest.approx(vehicle_rest_height(vehicle), abs=5e-4)
    assert _R_BtoW(d, body)[2, 2] > np.cos(np.deg2rad(2.0))
    assert np.abs(d.qvel).max() < 1e-3
    assert np.hypot(*(d.xpos[body][:2] - [0.2, 0.1])) < 0.02


@pytest.mark.parametrize("vehicle", VEHICLES)
def test_quarter_weight_per_rotor_hovers(vehicle):
    m = _model(vehicle, "mocap_lab", (0.0, 0.0, 1.0))
    d = mujoco.MjData(m)
    spec = vehicle_spec(vehicle)
    d.ctrl[:] = spec.mass_kg * GRAVITY_M_S2 / 4.0
    for _ in range(200):
        mujoco.mj_step(m, d)
    body = m.body(vehicle_body_name()).id
    assert np.abs(d.qacc[:6]).max() < 1e-6
    assert d.xpos[body][2] == pytest.approx(1.0 + spec.rest_height_m, abs=1e-6)
    acc = d.sensordata[m.sensor_adr[m.sensor("cf/accel").id] :][:3]
    np.testing.assert_allclose(acc, [0.0, 0.0, GRAVITY_M_S2], atol=1e-6)  # specific force, B
    d.ctrl[:] *= 1.2
    mujoco.mj_forward(m, d)
    assert d.qacc[2] == pytest.approx(0.2 * GRAVITY_M_S2, rel=1e-6)


def test_chase_camera_follows_the_vehicle():
    m = _model("crazyflie1_camera", "mocap_lab")
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    body = m.body(vehicle_body_name()).id
    cam = m.camera("chase").id
    offset0 = d.cam_xpos[cam] - d.xpos[body]
    d.qpos[m.jnt_qposadr[m.body_jntadr[body]] :][:3] = (1.5, -1.0, 1.2)
    mujoco.mj_forward(m, d)
    np.testing.assert_allclose(d.cam_xpos[cam] - d.xpos[body], offset0, atol=1e-9)
    view = -d.cam_xmat[cam].reshape(3, 3)[:, 2]
    to_vehicle = d.xpos[body] - d.cam_xpos[cam]
    assert view @ to_vehicle / np.linalg.norm(to_vehicle) > 0.999


def test_look_at_xyaxes_points_the_camera():
    xy = np.array(look_at_xyaxes((1.0, 2.0, 3.0), (0.0, 0.0, 1.0))).reshape(2, 3)
    z = np.cross(xy[0], xy[1])
    f = np.array([-1.0, -2.0, -2.0]) / 3.0
    np.testing.assert_allclose(-z, f, atol=1e-12)
    assert xy[0, 2] == pytest.approx(0.0)
    with pytest.raises(ValueError):
        look_at_xyaxes((0, 0, 2), (0, 0, 0))


def test_textures_are_deterministic_and_cornery():
    recipe = TextureRecipe("concrete", 512, 384, seed=7, base_rgb=(130, 130, 125))
    a = texture_png.__wrapped__(recipe)
    b = texture_png.__wrapped__(recipe)
    assert a == b
    assert texture_png(recipe) == a
    other = texture_png.__wrapped__(TextureRecipe("concrete", 512, 384, seed=8))
    assert other != a
    fast = cv2.FastFeatureDetector_create(20)
    for kind in ("concrete", "carpet", "plaster", "wood"):
        rgb = generate_rgb(TextureRecipe(kind, 512, 512, seed=3, base_rgb=(150, 140, 130)))
        gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        # Corners everywhere: every 128 px tile has some.
        tiles = [
            len(fast.detect(np.ascontiguousarray(gray[r : r + 128, c : c + 128])))
            for r in range(0, 512, 128)
            for c in range(0, 512, 128)
        ]
        assert min(tiles) >= 3, (kind, tiles)


def test_second_world_build_draws_no_texture_again():
    """The textures (the costly part of a build) are drawn once per process; a second build
    of the same world only looks them up. (A count, not a wall-clock bound: the machine's
    load must not decide a test.)"""
    from nanoflie.models.textures import generate_rgb, texture_png

    build_world("crazyflie1_camera", "mocap_lab")  # textures cached from here on
    drawn = texture_png.cache_info().misses
    calls = []
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(
            "nanoflie.models.textures.generate_rgb",
            lambda recipe: calls.append(recipe) or generate_rgb(recipe),
        )
        root = build_world("crazyflie1_camera", "mocap_lab")
        xml, assets = root.to_xml_string(), root.get_assets()
    assert texture_png.cache_info().misses == drawn and calls == []
    assert sum(len(v) for v in assets.values()) < 40e6
    assert all(k.endswith(".png") for k in assets)
    assert "<freejoint" in xml


def _render(m: mujoco.MjModel, d: mujoco.MjData, cam: str, seg: bool = False) -> np.ndarray:
    r = mujoco.Renderer(m, 240, 320)
    try:
        if seg:
            r.enable_segmentation_rendering()
        r.update_scene(d, camera=cam)
        return r.render()
    finally:
        r.close()


@pytest.mark.parametrize(
    "vehicle,room", [("crazyflie1_camera", "mocap_lab"), ("crazyflie21", "office")]
)
def test_renders_are_textured_and_show_self_occlusion(vehicle, room):
    m = _model(vehicle, room, (0.0, 0.0, 1.0))
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    PREVIEW_DIR.mkdir(parents=True, exist_ok=True)
    for cam in ("cf/pal", "overview"):
        img = _render(m, d, cam)
        cv2.imwrite(
            str(PREVIEW_DIR / f"test_{vehicle}_{room}_{cam.replace('/', '_')}.png"), img[:, :, ::-1]
        )
        assert img.std() > 25.0
        corners = cv2.FastFeatureDetector_create(20).detect(cv2.cvtColor(img, cv2.COLOR_RGB2GRAY))
        assert len(corners) > 150, (cam, len(corners))
    seg = _render(m, d, "cf/pal", seg=True)
    geom = seg[:, :, 0]
    objtype = seg[:, :, 1]
    base = m.body("cf/base").id
    is_geom = objtype == int(mujoco.mjtObj.mjOBJ_GEOM)
    own = np.zeros(geom.shape, bool)
    own[is_geom] = m.geom_bodyid[geom[is_geom]] == base
    rows = own.shape[0]
    if vehicle == "crazyflie1_camera":  # thesis fig. 3.23: the front motor mounts at the top
        assert own[: rows // 3].mean() > 0.03
        assert own[rows // 2 :].mean() < 0.01
    assert own.mean() < 0.3  # most of the view is the room


def test_the_options_geom_group_count_is_mujocos():
    import mujoco

    from nanoflie.sim.sensors.options import MJ_NGROUP

    assert MJ_NGROUP == mujoco.mjNGROUP
