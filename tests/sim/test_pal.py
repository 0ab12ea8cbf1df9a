"""The PAL camera chain: interlacing, noise, border, interference, corruption, fisheye geometry."""

from __future__ import annotations

import nanoflie  # noqa: F401  (sets MUJOCO_GL=egl before mujoco is imported)

# isort: split

import dataclasses

import cv2
import mujoco
import numpy as np
import pytest

from nanoflie.sim.sensors.options import (
    KINDS,
    BorderOptions,
    CorruptionOptions,
    InterferenceOptions,
    NoiseOptions,
    PalCameraOptions,
    snr_to_sigma_dn,
)
from nanoflie.sim.sensors.pal import PalCamera, camera_point_C, clean_options
from nanoflie.sim.sensors.pal_chain import (
    NoiseBank,
    add_sensor_noise,
    apply_interference,
    border_mask,
    weave,
)
from nanoflie.sim.sensors.pal_corruption import (
    BLUE_GREY,
    Corruption,
    apply_corruption,
    corruption_rate,
    draw_corruption,
)

pytestmark = pytest.mark.unit

FIELD = (288, 720)


def test_weave_puts_the_older_field_in_the_even_rows() -> None:
    older = np.full(FIELD, 10, np.uint8)
    newer = np.full(FIELD, 200, np.uint8)
    frame = weave(older, newer)
    assert frame.shape == (576, 720)
    assert (frame[0::2] == 10).all() and (frame[1::2] == 200).all()
    frame = weave(older, newer, older_rows="odd")
    assert (frame[1::2] == 10).all() and (frame[0::2] == 200).all()
    rgb = weave(np.zeros(FIELD + (3,), np.uint8), np.ones(FIELD + (3,), np.uint8))
    assert rgb.shape == (576, 720, 3) and rgb[1::2].min() == 1
    with pytest.raises(ValueError, match="older_rows"):
        weave(older, newer, older_rows="top")  # type: ignore[arg-type]


@pytest.mark.parametrize("snr_db", [50.0, 40.0])
def test_noise_std_matches_the_snr(snr_db: float) -> None:
    sigma = 255.0 / 10 ** (snr_db / 20)
    assert np.isclose(snr_to_sigma_dn(snr_db), sigma)
    image = np.full((576, 720), 128, np.uint8)
    opts = NoiseOptions(snr_db=snr_db)
    rng = np.random.default_rng(0)
    diff = add_sensor_noise(image, opts, rng).astype(float) - 128
    assert abs(diff.mean()) < 0.01
    assert abs(diff.std() - sigma) < 0.02 * sigma  # rounding included
    bank = NoiseBank(image.shape, opts, rng)
    samples = np.stack([bank.sample(rng) for _ in range(4)]).astype(float)
    assert abs(samples.std() - sigma) < 0.02 * sigma
    assert not np.array_equal(samples[0], samples[1])


def test_border_mask_fractions() -> None:
    mask = border_mask((576, 720), BorderOptions(left_frac=0.05, right_frac=0.02,
                                                 top_frac=0.03, bottom_frac=0.01))
    cols, rows = mask.any(axis=0), mask.any(axis=1)
    assert np.argmax(cols) == 36 and cols[::-1].argmax() == round(0.02 * 720)
    assert np.argmax(rows) == round(0.03 * 576) and rows[::-1].argmax() == round(0.01 * 576)
    rounded = border_mask((576, 720), BorderOptions(corner_radius_frac=0.2))
    assert rounded.sum() < mask.sum() and not rounded[20, 30] and rounded[288, 30]


def test_corruption_rate_over_2000_frames() -> None:
    rng = np.random.default_rng(7)
    for rate in (0.05, 0.2):
        opts = CorruptionOptions(rate=rate)
        n = 2000
        hits = sum(draw_corruption(576, opts, 3.9, rng).corrupt for _ in range(n))
        assert abs(hits - n * rate) < 4 * np.sqrt(n * rate * (1 - rate))
    grows = CorruptionOptions(rate=0.02, rate_per_volt=0.2, vbat_nominal_v=3.9, rate_max=0.2)
    assert corruption_rate(grows, 4.1) == 0.02
    assert np.isclose(corruption_rate(grows, 3.4), 0.12)
    assert corruption_rate(grows, 2.5) == 0.2
    assert corruption_rate(CorruptionOptions(enabled=False), 3.0) == 0.0


@pytest.mark.parametrize("kind", KINDS)
def test_every_corruption_kind_shows_in_the_black_border(kind: str) -> None:
    rng = np.random.default_rng(11)
    image = np.full((576, 720), 150, np.uint8)
    mask = border_mask(image.shape, BorderOptions())
    image[~mask] = 0
    only = {f"weight_{k}": float(k == kind) for k in KINDS}
    opts = CorruptionOptions(rate=1.0, rate_max=1.0, **only)
    for _ in range(20):
        corruption = draw_corruption(576, opts, 3.9, rng)
        assert corruption.kind == kind
        out = apply_corruption(image, corruption)
        assert out.shape == image.shape and not np.array_equal(out, image)
        if kind == "contrast" and corruption.row1 - corruption.row0 < 1:
            continue
        assert (out[~mask] > 20).sum() > 0, corruption  # the thesis' detector would see it
    blue = apply_corruption(np.zeros((4, 5, 3), np.uint8), Corruption("blue", 0, 4))
    assert (blue == [0, 0, 255]).all()
    assert (apply_corruption(image, Corruption("lost_rows", 500, 576))[500:] == BLUE_GREY).all()


def test_row_shift_is_a_pixel_clock_offset() -> None:
    opts = CorruptionOptions(rate=1.0, rate_max=1.0, weight_row_shift=1.0, weight_vertical_shift=0,
                             weight_contrast=0, weight_snow=0, weight_lost_rows=0, weight_blue=0)
    rng = np.random.default_rng(2)
    shifts = [abs(draw_corruption(576, opts, 3.9, rng).shift_px) for _ in range(200)]
    assert min(shifts) >= round(0.5 * 13.5) and max(shifts) <= round(3.0 * 13.5)
    image = np.tile(np.arange(720, dtype=np.uint16) % 256, (576, 1)).astype(np.uint8)
    out = apply_corruption(image, Corruption("row_shift", 100, 576, 27))
    assert np.array_equal(out[:100], image[:100])
    assert np.array_equal(out[100:, 27:], image[100:, :-27]) and (out[100:, :27] == 0).all()


def _interference_strength(thrust: float, opts: InterferenceOptions, seed: int) -> float:
    rng = np.random.default_rng(seed)
    image = np.full((576, 720), 120, np.uint8)
    diffs = []
    for _ in range(60):
        out, _ = apply_interference(image, thrust, opts, rng)
        diffs.append(np.abs(out.astype(float) - image).mean())
    return float(np.mean(diffs))


def test_interference_grows_with_thrust_and_vanishes_with_the_regulator() -> None:
    unregulated = InterferenceOptions(regulator=False)
    strengths = [_interference_strength(t, unregulated, 5) for t in (0.0, 0.3, 0.6, 0.95)]
    assert strengths[0] == 0.0
    assert strengths[1] > 0.5 and all(np.diff(strengths) > 0), strengths
    assert _interference_strength(0.95, InterferenceOptions(regulator=True), 5) == 0.0
    rng = np.random.default_rng(1)
    shifts = [apply_interference(np.zeros((576, 720), np.uint8), 0.9, unregulated, rng)[1]
              for _ in range(200)]
    jumps = np.array([r.shift_rows for r in shifts])
    assert 0.6 * 6.0 * 0.9 < jumps.std() < 1.4 * 6.0 * 0.9  # "the whole image moves up and down"
    assert np.mean([r.bars for r in shifts]) == pytest.approx(8.0 * 0.9, rel=0.2)


# --- rendering -----------------------------------------------------------------------------------

SCENE = """
<mujoco>
  <visual>
    <headlight ambient="0 0 0" diffuse="0 0 0" specular="0 0 0"/>
    <quality shadowsize="0"/>
  </visual>
  <asset><material name="glow" emission="1" rgba="1 1 1 1"/></asset>
  <worldbody>
    <camera name="pal" pos="0.1 -0.2 1.0" xyaxes="0 -1 0 0 0 1"/>
    {spheres}
    <body name="mover" mocap="true" pos="0 0 0">
      <geom type="sphere" size="{mover_radius}" material="glow" contype="0" conaffinity="0"/>
    </body>
  </worldbody>
</mujoco>
"""
RADIUS = 0.012
MOVER_RADIUS = 0.03  # larger: one field samples every other row


def _blobs(image: np.ndarray) -> np.ndarray:
    """Intensity-weighted centroids (u, v) of the bright blobs."""
    n, labels = cv2.connectedComponents((image > 12).astype(np.uint8))
    weights = image.astype(float)
    vs, us = np.mgrid[0:image.shape[0], 0:image.shape[1]]
    out = []
    for k in range(1, n):
        w = weights * (labels == k)
        out.append([(w * us).sum() / w.sum(), (w * vs).sum() / w.sum()])
    return np.array(out).reshape(-1, 2)


@pytest.fixture(scope="module")
def scene():
    camera = PalCameraOptions()
    # place spheres 1 m out along the bearings of chosen pixels, incl. near the corners
    from nanoflie.core.geometry.camera_models import pal_fisheye_default

    fisheye = pal_fisheye_default()
    targets = np.array([[359.5, 287.5], [60, 50], [670, 60], [55, 530], [680, 520], [200, 400],
                        [520, 150], [30, 288], [360, 25]])
    bearings_C = fisheye.unproject(targets)
    # camera: pos (0.1, -0.2, 1), x_cam = -Y_W, y_cam = Z_W, looks along +X_W
    R_CtoW = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], float)  # columns: x_C, y_C, z_C in W
    p_W = np.array([0.1, -0.2, 1.0]) + bearings_C @ R_CtoW.T
    spheres = "\n".join(
        f'<geom type="sphere" size="{RADIUS}" pos="{p[0]} {p[1]} {p[2]}" material="glow" '
        'contype="0" conaffinity="0"/>' for p in p_W)
    model = mujoco.MjModel.from_xml_string(SCENE.format(spheres=spheres, mover_radius=MOVER_RADIUS))
    data = mujoco.MjData(model)
    data.mocap_pos[0] = [-5.0, 0.0, 0.0]  # behind the camera: out of view
    mujoco.mj_forward(model, data)
    cam = PalCamera(model, "pal", clean_options(camera), np.random.default_rng(0))
    yield model, data, cam, p_W
    cam.close()


def test_fisheye_remap_geometry_matches_the_fov_model(scene) -> None:
    model, data, cam, p_W = scene
    older, newer = cam.render_field(data, 0), cam.render_field(data, 1)
    frame = cam.compose(older, newer, t_capture=0.0, thrust_frac=0.0, vbat_v=4.0, seq=0)
    assert frame is not None and frame.image.shape == (576, 720) and not frame.corrupt
    expected, valid = cam.intrinsics().project(camera_point_C(model, data, "pal", p_W))
    assert valid.all()
    found = _blobs(frame.image)
    assert len(found) == len(expected)
    dist = np.linalg.norm(found[:, None, :] - expected[None, :, :], axis=2)
    assert dist.min(axis=0).max() < 1.0, dist.min(axis=0)


def test_interlaced_fields_show_20_ms_of_motion(scene) -> None:
    model, data, cam, _ = scene
    velocity = np.array([0.0, 3.0, 0.8])  # m/s in W: leftwards and up in the image
    p0 = np.array([1.1, -0.45, 0.85])
    dt = cam.options.field_dt
    data.mocap_pos[0] = p0
    mujoco.mj_forward(model, data)
    older = cam.render_field(data, cam.options.older_parity)
    data.mocap_pos[0] = p0 + velocity * dt
    mujoco.mj_forward(model, data)
    newer = cam.render_field(data, 1 - cam.options.older_parity)
    frame = cam.compose(older, newer, t_capture=dt, thrust_frac=0.0, vbat_v=4.0, seq=1)
    assert frame is not None
    uv0, _ = cam.intrinsics().project(camera_point_C(model, data, "pal", [p0]))
    uv1, _ = cam.intrinsics().project(camera_point_C(model, data, "pal", [p0 + velocity * dt]))
    older_parity = cam.options.older_parity

    def field_blobs(parity: int) -> np.ndarray:
        blobs = _blobs(frame.image[parity::2])
        return blobs * [1.0, 2.0] + [0.0, parity]  # field rows -> frame rows

    # the centre sphere is static; take the blob nearest to each prediction
    blobs_old, blobs_new = field_blobs(older_parity), field_blobs(1 - older_parity)
    near_even = blobs_old[np.argmin(np.linalg.norm(blobs_old - uv0, axis=1))]
    near_odd = blobs_new[np.argmin(np.linalg.norm(blobs_new - uv1, axis=1))]
    assert np.linalg.norm(uv1 - uv0) > 15.0  # a clearly visible interlace comb
    assert np.linalg.norm(near_even - uv0) < 1.0 and np.linalg.norm(near_odd - uv1) < 1.0
    assert np.linalg.norm((near_odd - near_even) - (uv1 - uv0)) < 1.0
    data.mocap_pos[0] = [-5.0, 0.0, 0.0]
    mujoco.mj_forward(model, data)


def test_compose_timing_drops_and_ground_truth(scene) -> None:
    model, data, _, _ = scene
    opts = dataclasses.replace(PalCameraOptions(), drop_prob=0.3,
                               corruption=CorruptionOptions(rate=0.2))
    cam = PalCamera(model, "pal", opts, np.random.default_rng(4))
    field = np.full(FIELD, 100, np.uint8)
    lags, drops, corrupt = [], 0, 0
    for seq in range(600):
        frame = cam.compose(field, field, t_capture=seq * 0.04, thrust_frac=0.5, vbat_v=3.9,
                            seq=seq)
        assert cam.last_report is not None and cam.last_report.seq == seq
        if frame is None:
            drops += 1
            assert cam.last_report.dropped
            continue
        lags.append(frame.t_receive - frame.t_capture)
        assert frame.corrupt == cam.last_report.corruption.corrupt
        corrupt += frame.corrupt
    cam.close()
    assert abs(drops - 180) < 4 * np.sqrt(600 * 0.3 * 0.7)
    assert abs(corrupt - 0.2 * (600 - drops)) < 4 * np.sqrt(420 * 0.2 * 0.8)
    assert min(lags) >= 0.001 - 1e-12 and abs(np.mean(lags) - 0.0215) < 0.002
    assert abs(np.std(lags) - 0.0105) < 0.002


def test_unknown_camera_name_is_a_scenario_error(scene) -> None:
    from nanoflie.core.errors import ScenarioError

    model = scene[0]
    with pytest.raises(ScenarioError, match="allowed: \\['pal'\\]"):
        PalCamera(model, "cf/pal", PalCameraOptions(), np.random.default_rng(0))


@pytest.mark.parametrize("older_field", ["even", "odd"])
def test_field_order_puts_the_older_field_in_its_rows(scene, older_field: str) -> None:
    model, data, _, _ = scene
    cam = PalCamera(model, "pal", clean_options(PalCameraOptions(older_field=older_field)),
                    np.random.default_rng(0))
    p0, velocity = np.array([1.1, -0.45, 0.85]), np.array([0.0, 3.0, 0.8])
    data.mocap_pos[0] = p0
    mujoco.mj_forward(model, data)
    older = cam.render_field(data, cam.options.older_parity)
    data.mocap_pos[0] = p0 + velocity * cam.options.field_dt
    mujoco.mj_forward(model, data)
    newer = cam.render_field(data, 1 - cam.options.older_parity)
    frame = cam.compose(older, newer, t_capture=0.02, thrust_frac=0.0, vbat_v=4.0, seq=0)
    cam.close()
    data.mocap_pos[0] = [-5.0, 0.0, 0.0]
    mujoco.mj_forward(model, data)
    uv0, _ = cam.intrinsics().project(camera_point_C(model, data, "pal", [p0]))
    rows = frame.image[cam.options.older_parity::2]  # the older field's rows
    blobs = _blobs(rows) * [1.0, 2.0] + [0.0, cam.options.older_parity]
    assert np.min(np.linalg.norm(blobs - uv0, axis=1)) < 1.0  # the mover where it was 20 ms ago


def test_border_frustum_keeps_the_geometry_and_shrinks_the_render(scene) -> None:
    model, data, clean_cam, p_W = scene
    opts = dataclasses.replace(
        PalCameraOptions(), noise=NoiseOptions(enabled=False),
        corruption=CorruptionOptions(enabled=False))  # border on, regulator on (no interference)
    cam = PalCamera(model, "pal", opts, np.random.default_rng(0))
    assert cam.view.width * cam.view.height < 0.8 * clean_cam.view.width * clean_cam.view.height
    frame = cam.compose(cam.render_field(data, 0), cam.render_field(data, 1), t_capture=0.0,
                        thrust_frac=0.0, vbat_v=4.0, seq=0)
    cam.close()
    expected, _ = cam.intrinsics().project(camera_point_C(model, data, "pal", p_W))
    found = _blobs(frame.image)
    assert len(found) == len(expected)  # every marker is inside the active area
    dist = np.linalg.norm(found[:, None, :] - expected[None, :, :], axis=2)
    assert dist.min(axis=0).max() < 1.0, dist.min(axis=0)
    mask = border_mask(frame.image.shape, opts.border)
    assert (frame.image[~mask] == 0).all()


def test_rendered_frames_have_the_configured_snr() -> None:
    """Two frames of the same rendered fields differ only by the sensor noise (SNR 50 dB)."""
    model = mujoco.MjModel.from_xml_string(_TEXTURED_ROOM)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    for snr_db in (50.0, 44.0):
        opts = dataclasses.replace(PalCameraOptions(), noise=NoiseOptions(snr_db=snr_db),
                                   corruption=CorruptionOptions(enabled=False))
        with PalCamera(model, "pal", opts, np.random.default_rng(3)) as cam:
            older, newer = cam.render_field(data, 0), cam.render_field(data, 1)
            a, b = (cam.compose(older, newer, t_capture=0.0, thrust_frac=0.0, vbat_v=4.0,
                                seq=s).image.astype(float) for s in (0, 1))
            clean = weave(older, newer).astype(float)
        lit = (clean > 8) & (clean < 247)  # away from clipping (and the black border)
        assert lit.mean() > 0.5 and clean[lit].std() > 10  # a textured, lit scene
        sigma = np.std((a - b)[lit]) / np.sqrt(2.0)
        assert abs(20 * np.log10(255.0 / sigma) - snr_db) < 0.3, sigma
        assert abs(np.mean((a - clean)[lit])) < 0.05  # zero-mean


def test_corrupted_frame_rate_follows_the_battery() -> None:
    """Rate = clip(rate + rate_per_volt * (nominal - vbat), 0, rate_max), within 4 sigma."""
    model = mujoco.MjModel.from_xml_string(_TEXTURED_ROOM)
    corruption = CorruptionOptions(rate=0.02, rate_per_volt=0.25, vbat_nominal_v=4.0,
                                   rate_max=0.2)
    opts = dataclasses.replace(PalCameraOptions(), corruption=corruption,
                               noise=NoiseOptions(enabled=False))
    cam = PalCamera(model, "pal", opts, np.random.default_rng(9))
    field = np.full(FIELD, 90, np.uint8)
    n = 1200
    for vbat, rate in ((4.1, 0.02), (3.6, 0.12), (3.0, 0.2)):
        hits = 0
        for seq in range(n):
            frame = cam.compose(field, field, t_capture=0.0, thrust_frac=0.5, vbat_v=vbat, seq=seq)
            assert frame is not None and frame.corrupt == cam.last_report.corruption.corrupt
            hits += frame.corrupt
        assert abs(hits - n * rate) < 4 * np.sqrt(n * rate * (1 - rate)), (vbat, hits / n)
    cam.close()


def test_culling_leaves_the_frame_unchanged() -> None:
    """The vehicle's own hidden parts and the geoms outside the view are not drawn."""
    from dm_control import mjcf

    from nanoflie.models.vehicle import build_vehicle

    root = mjcf.from_xml_string(_TEXTURED_ROOM.replace(
        '<camera name="pal" pos="0 0 1" xyaxes="0 -1 0 0 0 1"/>', ""))
    root.worldbody.attach(build_vehicle("crazyflie1_camera")).add("freejoint")
    model = mujoco.MjModel.from_xml_string(root.to_xml_string(), root.get_assets())
    data = mujoco.MjData(model)
    data.qpos[:3] = [0.3, -0.2, 1.0]
    mujoco.mj_forward(model, data)
    opts = clean_options(PalCameraOptions())
    fast = PalCamera(model, "cf/pal", opts, np.random.default_rng(0))
    slow = PalCamera(model, "cf/pal", dataclasses.replace(opts, cull=False),
                     np.random.default_rng(0))
    hidden = fast._renderer.hidden
    names = [model.geom(i).name for i in np.nonzero(hidden)[0]]
    assert hidden.sum() >= 4 and all(n.startswith("cf/") for n in names), names
    for yaw in (0.0, 2.0):  # two headings: different walls in view
        data.qpos[3:7] = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
        mujoco.mj_forward(model, data)
        assert np.array_equal(fast.render_field(data, 0), slow.render_field(data, 0))
        assert fast._renderer.culled_last > hidden.sum()  # also geoms outside the frustum
    fast.close()
    slow.close()


_TEXTURED_ROOM = """
<mujoco>
  <visual><quality shadowsize="0"/></visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" width="256" height="256" rgb1=".8 .7 .6"
             rgb2=".3 .3 .35" mark="random" random="0.1" markrgb="1 1 1"/>
    <material name="grid" texture="grid" texrepeat="6 6"/>
  </asset>
  <worldbody>
    <light pos="0 0 2.5" dir="0 0 -1" castshadow="false"/>
    <geom type="plane" size="4 4 0.1" material="grid"/>
    <geom type="box" pos="2.5 0 1.2" size="0.05 4 1.2" material="grid"/>
    <geom type="box" pos="0 2.5 1.2" size="4 0.05 1.2" material="grid"/>
    <geom type="box" pos="0 -2.5 1.2" size="4 0.05 1.2" material="grid"/>
    <geom type="box" pos="0 0 2.45" size="4 4 0.05" material="grid"/>
    <camera name="pal" pos="0 0 1" xyaxes="0 -1 0 0 0 1"/>
  </worldbody>
</mujoco>
"""
