"""Options of nanoflie.control, apart from the implementations."""

from __future__ import annotations

from dataclasses import dataclass

from nanoflie.core.config import bounded


@dataclass(frozen=True)
class ThesisPidOptions:
    kp_xy_deg_m: float = bounded(21.0, 0.0, 200.0)
    ki_xy_deg_ms: float = bounded(0.0, 0.0, 200.0, "the thesis used PD (no integral)")
    kd_xy_deg_s_m: float = bounded(14.0, 0.0, 200.0)
    i_limit_xy_m_s: float = bounded(1.0, 0.0, 100.0)
    kp_z_pwm_m: float = bounded(15000.0, 0.0, 1e6)
    ki_z_pwm_ms: float = bounded(20000.0, 0.0, 1e6)
    kd_z_pwm_s_m: float = bounded(9000.0, 0.0, 1e6)
    i_limit_z_m_s: float = bounded(0.25, 0.0, 100.0, "integral clamp, in m s")
    hover_thrust_pwm: float = bounded(55000.0, 0.0, 65535.0, "constant thrust offset")
    kp_yaw_deg_s_deg: float = bounded(2.0, 0.0, 50.0)
    max_angle_deg: float = bounded(
        25.0, 1.0, 60.0, "tilt limit; the loaded vehicle holds altitude to about 24 deg"
    )
    max_yawrate_deg_s: float = bounded(90.0, 0.0, 720.0)
    thrust_min_pwm: float = bounded(20000.0, 0.0, 65535.0)
    thrust_max_pwm: float = bounded(60000.0, 0.0, 65535.0)
    thrust_range_pwm: float = bounded(6000.0, 0.0, 65535.0, "threshold on |thrust - hover|")
    d_cutoff_hz: float = bounded(1.0, 0.0, 1000.0, "low-pass on the D term; 0 = off")
    max_dt_s: float = bounded(0.5, 0.001, 10.0, "a larger pose gap resets the D terms")


@dataclass(frozen=True)
class PredictiveOptions:
    tau_s: float = bounded(0.12, 0.01, 2.0, "acceleration lag of the attitude loop + motors")
    actuation_delay_s: float = bounded(0.007, 0.0, 1.0, "radio latency to the vehicle")
    q_pos: float = bounded(4.0, 0.0, 1e6, "LQR weight on position (1/m^2)")
    q_vel: float = bounded(1.0, 0.0, 1e6)
    q_acc: float = bounded(0.0, 0.0, 1e6)
    r_acc: float = bounded(0.5, 1e-6, 1e6, "LQR weight on the commanded acceleration")
    q_pos_z: float = bounded(10.0, 0.0, 1e6)
    r_acc_z: float = bounded(0.2, 1e-6, 1e6)
    meas_std_m: float = bounded(0.02, 1e-5, 10.0, "expected pose noise")
    accel_noise_m_s2: float = bounded(0.5, 1e-5, 100.0, "process noise on velocity")
    bias_walk_m_s2: float = bounded(0.05, 0.0, 10.0)
    hover_thrust_pwm: float = bounded(55000.0, 0.0, 65535.0)
    pwm_per_m_s2: float = bounded(2200.0, 1.0, 1e6, "thrust slope about hover")
    kp_yaw_deg_s_deg: float = bounded(2.0, 0.0, 50.0)
    max_angle_deg: float = bounded(20.0, 1.0, 60.0)
    max_yawrate_deg_s: float = bounded(90.0, 0.0, 720.0)
    thrust_min_pwm: float = bounded(20000.0, 0.0, 65535.0)
    thrust_max_pwm: float = bounded(60000.0, 0.0, 65535.0)
    max_accel_m_s2: float = bounded(4.0, 0.1, 50.0)
