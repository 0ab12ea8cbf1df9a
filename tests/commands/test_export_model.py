"""``nanoflie export-model``: a standalone MJCF that plain MuJoCo loads and flies."""

import mujoco
import numpy as np
import pytest

from nanoflie.commands.cli import main
from nanoflie.core.constants import GRAVITY_M_S2
from nanoflie.models.specs import MOTOR_SPIN, vehicle_spec
from nanoflie.sim.options import MotorOptions
from nanoflie.sim.power import motor_thrust_n, pwm_for_thrust, resolve_motors

pytestmark = pytest.mark.system


@pytest.fixture(scope="module")
def cf2_xml(tmp_path_factory):
    out = tmp_path_factory.mktemp("export")
    assert main(["export-model", "crazyflie21", "--out", str(out)]) == 0
    return out / "crazyflie21.xml"


def _hover_thrust_n() -> float:
    """Per-rotor thrust at the hover PWM, from the crazyflie21's own curve."""
    o = resolve_motors(MotorOptions(), "crazyflie21")
    vref = MotorOptions().foerster_vref_v
    weight = vehicle_spec("crazyflie21").mass_kg * GRAVITY_M_S2
    return motor_thrust_n(pwm_for_thrust(weight / 4, vref, o), vref, o)


def _tilt_deg(q_wxyz) -> float:
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, np.asarray(q_wxyz, float))
    return float(np.degrees(np.arccos(np.clip(R[8], -1.0, 1.0))))


def _yaw_deg(q_wxyz) -> float:
    w, x, y, z = q_wxyz
    return float(np.degrees(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))))


def _fly(xml, thrusts, seconds=1.0):
    m = mujoco.MjModel.from_xml_path(str(xml))
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "hover"))
    z0 = float(d.qpos[2])
    d.ctrl[:] = thrusts
    for _ in range(round(seconds / m.opt.timestep)):
        mujoco.mj_step(m, d)
    return m, d, z0


def test_export_has_everything_a_model_needs(cf2_xml):
    m = mujoco.MjModel.from_xml_path(str(cf2_xml))
    assert m.njnt == 1 and m.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    free = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "cf/")
    assert m.body_subtreemass[free] == pytest.approx(vehicle_spec("crazyflie21").mass_kg)
    for kind, name in (
        (mujoco.mjtObj.mjOBJ_SENSOR, "cf/gyro"),
        (mujoco.mjtObj.mjOBJ_SENSOR, "cf/accel"),
        (mujoco.mjtObj.mjOBJ_CAMERA, "cf/pal"),
    ):
        assert mujoco.mj_name2id(m, kind, name) >= 0, name
    assert m.nu == 4
    k = MotorOptions().torque_per_thrust_m
    assert np.allclose(m.actuator_gear[:, 2], 1.0)
    assert np.allclose(m.actuator_gear[:, 5], [-s * k for s in MOTOR_SPIN])


def test_four_hover_thrusts_hold_it_level(cf2_xml):
    _, d, z0 = _fly(cf2_xml, [_hover_thrust_n()] * 4, seconds=1.0)
    assert abs(float(d.qpos[2]) - z0) < 0.003
    assert _tilt_deg(d.qpos[3:7]) < 1.0


def test_differential_thrust_turns_it_the_expected_way(cf2_xml):
    f, df = _hover_thrust_n(), 0.1 * _hover_thrust_n()
    # More thrust on the counter-clockwise rotors (M1, M3), same sum: the reaction turns the
    # body clockwise seen from above, i.e. negative yaw.
    thrusts = [f + df * s for s in MOTOR_SPIN]
    _, d, z0 = _fly(cf2_xml, thrusts, seconds=0.5)
    assert d.qvel[5] < 0.0 and _yaw_deg(d.qpos[3:7]) < -5.0
    assert abs(float(d.qpos[2]) - z0) < 0.005 and _tilt_deg(d.qpos[3:7]) < 1.0


def test_room_exports_and_loads(tmp_path):
    assert (
        main(["export-model", "mocap_lab", "--out", str(tmp_path), "--motor-lag-s", "0.072"]) == 0
    )
    m = mujoco.MjModel.from_xml_path(str(tmp_path / "mocap_lab.xml"))
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "chase") >= 0
    assert m.na == 4 and m.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE


def test_bad_name_exits_2_naming_the_choices(tmp_path, capsys):
    assert main(["export-model", "crazyflie3", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "crazyflie3" in err and "crazyflie21" in err and "mocap_lab" in err
    assert main(["export-model", "office", "--out", str(tmp_path), "--vehicle", "x"]) == 2


def test_out_folder_of_something_else_is_refused_unless_force(tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("mine")
    assert main(["export-model", "crazyflie21", "--out", str(tmp_path)]) == 2
    assert "another run" in capsys.readouterr().err and not (tmp_path / "crazyflie21.xml").exists()
    assert main(["export-model", "crazyflie21", "--out", str(tmp_path), "--force"]) == 0
    assert main(["export-model", "crazyflie21", "--out", str(tmp_path)]) == 0  # its own export
    assert (tmp_path / "notes.txt").read_text() == "mine"


def test_snapshot_refuses_a_folder_of_other_files(tmp_path, capsys):
    (tmp_path / "metrics.json").write_text("{}")
    assert main(["snapshot", "hover_mocap", "--out", str(tmp_path)]) == 2
    assert "another run" in capsys.readouterr().err
