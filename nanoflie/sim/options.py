"""Options of nanoflie.sim, apart from the implementations."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Literal

from nanoflie.core.config import bounded
from nanoflie.firmware.options import RATE_LOOP_HZ, CommanderOptions, GyroBiasOptions
from nanoflie.models.specs import YAW_TORQUE_PER_THRUST_M
from nanoflie.sim.sensors.options import BaroOptions, ImuOptions

CurveName = Literal["vehicle", "cubic", "foerster2015"]


@dataclass(frozen=True)
class AeroOptions:
    rotor_drag: bool = True
    drag_k_xy: float = 9.1785e-7
    drag_k_z: float = 10.311e-7
    ground_effect: bool = True
    rotor_radius_m: float = bounded(0.0225, 0.001, 0.2)
    ground_effect_max_gain: float = bounded(1.6, 1.0, 3.0)


@dataclass(frozen=True)
class DisturbanceOptions:
    enabled: bool = True
    turbulence_std_m_s: float = bounded(0.12, 0.0, 5.0, "per-axis horizontal wind std")
    turbulence_z_ratio: float = bounded(0.3, 0.0, 2.0, "vertical wind std / horizontal")
    turbulence_tau_s: float = bounded(1.5, 0.01, 60.0, "wind correlation time")
    gust_rate_hz: float = bounded(0.05, 0.0, 10.0)
    gust_speed_m_s: float = bounded(0.6, 0.0, 10.0)
    gust_duration_s: float = bounded(0.8, 0.01, 10.0)
    body_drag_n_per_m_s: float = bounded(0.004, 0.0, 1.0, "linear airframe drag")
    torque_std_nm: float = bounded(2.0e-6, 0.0, 1e-3, "random torque from recirculation")
    torque_tau_s: float = bounded(0.2, 0.01, 10.0)


@dataclass(frozen=True)
class LinkOptions:
    latency_mean_s: float = bounded(0.0064, 0.0, 1.0)
    latency_std_s: float = bounded(0.0022, 0.0, 1.0)
    latency_min_s: float = bounded(0.001, 0.0, 1.0)
    loss: float = bounded(0.0, 0.0, 1.0, "probability a packet is lost")
    throughput_cap_b_s: float = bounded(5900.0, 100.0, 1e6, "downlink bytes/s before queueing")
    congested_latency_s: float = bounded(0.038, 0.0, 1.0)
    packet_overhead_b: int = bounded(2, 0, 64, "header + ack bytes per packet")


@dataclass(frozen=True)
class MocapOptions:
    rate_hz: float = bounded(100.0, 1.0, 1000.0)
    lag_s: float = bounded(0.003, 0.0, 2.0, "measurement to arrival")
    lag_jitter_s: float = bounded(0.0, 0.0, 0.5)
    noise_std_m: float = bounded(0.003, 0.0, 1.0, "per-axis Gaussian position noise")
    noise_yaw_deg: float = bounded(0.2, 0.0, 45.0)
    dropout: float = bounded(0.0, 0.0, 1.0, "probability a sample is lost")
    # Windows [t0, t1) of flight time with no samples at all (the markers occluded).
    outages_s: tuple[tuple[float, float], ...] = ()


@dataclass(frozen=True)
class MotorOptions:
    curve: CurveName = bounded(
        "vehicle",
        doc="thrust calibration; vehicle: crazyflie1_camera cubic, crazyflie21 foerster2015",
    )
    thrust_poly: tuple[float, float, float, float] = (-0.014831, 0.047245, -0.018474, 0.005961)
    thrust_scale: float = bounded(0.42, 0.05, 5.0, "multiplies the CF2 legacy-prop curve")
    foerster_vref_v: float = bounded(3.8, 3.0, 4.3, "battery voltage at which Förster's fit holds")
    lag: bool = True
    time_constant_s: float = bounded(0.072, 0.001, 1.0, "first-order motor lag (arXiv 2404.07837)")
    torque_per_thrust_m: float = bounded(
        YAW_TORQUE_PER_THRUST_M, 0.0, 0.05, "yaw torque / thrust (Förster)"
    )
    imbalance: bool = True
    imbalance_std: float = bounded(0.015, 0.0, 0.2, "relative std of per-motor thrust gain")
    omega_per_pwm: float = 0.04076521  # rad/s per PWM count (Förster 2015)
    omega_offset: float = 380.8359  # rad/s


@dataclass(frozen=True)
class BatteryOptions:
    discharge: bool = True
    capacity_mah: float = bounded(170.0, 1.0, 10000.0)
    initial_soc: float = bounded(1.0, 0.0, 1.0)
    internal_resistance_ohm: float = bounded(0.10, 0.0, 5.0)
    electronics_current_a: float = bounded(0.06, 0.0, 5.0, "MCU, radio, sensors")
    camera_current_a: float = bounded(0.45, 0.0, 5.0, "camera + 5.8 GHz transmitter")
    motor_power_coeff: float = bounded(78.0, 0.0, 1000.0, "electrical W per rotor per N^1.5")
    low_v: float = 3.2


@dataclass(frozen=True)
class TelemetryOptions:
    attitude_hz: float = bounded(100.0, 0.0, 500.0)
    imu_hz: float = bounded(100.0, 0.0, 500.0)
    baro_hz: float = bounded(0.0, 0.0, 100.0, "0 until the barometer model is enabled")
    battery_hz: float = bounded(10.0, 0.0, 100.0)


@dataclass(frozen=True)
class WorldOptions:
    room: Literal["mocap_lab", "office"] = "mocap_lab"
    physics_dt: float = bounded(0.002, 0.0005, 0.004, "must divide the firmware rate loop")
    start_p: tuple[float, float, float] = (0.0, 0.0, 0.0)
    start_yaw_deg: float = bounded(0.0, -180.0, 180.0)
    contact_gate: bool = True  # skip collision detection while nothing is within reach
    physics: Literal["mujoco", "freeflight"] = field(
        default="mujoco",
        metadata={
            "doc": "freeflight: while the contact gate has contacts off, firmware, aero and a "
            "compiled rigid-body step run in one call per host interval (MuJoCo to rounding)"
        },
    )


@dataclass(frozen=True)
class VehicleOptions:
    model: Literal["crazyflie1_camera", "crazyflie21"] = "crazyflie1_camera"
    firmware: Literal["cf1_2014", "cf2"] = "cf1_2014"
    camera_powered: bool = True
    regulator: bool = True
    payload: bool = True  # crazyflie1_camera only: False flies the bare 18.46 g Crazyflie
    motors: MotorOptions = field(default_factory=MotorOptions)
    battery: BatteryOptions = field(default_factory=BatteryOptions)
    aero: AeroOptions = field(default_factory=AeroOptions)
    disturbance: DisturbanceOptions = field(default_factory=DisturbanceOptions)
    imu: ImuOptions = field(default_factory=ImuOptions)
    baro: BaroOptions = field(default_factory=BaroOptions)
    commander: CommanderOptions = field(default_factory=CommanderOptions)
    gyro_bias: GyroBiasOptions = field(default_factory=GyroBiasOptions)
    telemetry: TelemetryOptions = field(default_factory=TelemetryOptions)
    link: LinkOptions = field(default_factory=LinkOptions)
    extpos_from_mocap: bool = field(
        default=False,
        metadata={"doc": "cf2 only: the vehicle's own mocap feeds the onboard Kalman (extpos)"},
    )
    extpos_mocap: MocapOptions = field(default_factory=MocapOptions)

    def __post_init__(self) -> None:
        if self.extpos_from_mocap and self.firmware != "cf2":
            raise ValueError(
                "vehicle.extpos_from_mocap needs vehicle.firmware: cf2 (the cf1_2014 "
                f"firmware has no external-position input), got {self.firmware!r}"
            )


def rate_loop_divider(physics_dt: float, rate_hz: float) -> int | None:
    """Physics steps per firmware rate-loop tick, or None when the tick is not whole steps."""
    n = round(1.0 / (rate_hz * physics_dt))
    return n if n >= 1 and abs(n * physics_dt * rate_hz - 1.0) <= 1e-6 else None


def allowed_physics_dts(rate_hz: float) -> list[float]:
    """The physics steps within ``world.physics_dt``'s bounds that divide a ``rate_hz`` loop."""
    meta = {f.name: f.metadata for f in dataclasses.fields(WorldOptions)}["physics_dt"]
    lo, hi = meta["min"], meta["max"]
    out, k = [], 1
    while 1.0 / (rate_hz * k) >= lo:
        if 1.0 / (rate_hz * k) <= hi:
            out.append(1.0 / (rate_hz * k))
        k += 1
    return out


def check_physics_dt(physics_dt: float, firmware: str) -> None:
    """Raise a ValueError unless ``physics_dt`` is a whole fraction of ``firmware``'s rate loop
    (a whole number of physics steps per tick); the message lists the allowed steps."""
    rate_hz = RATE_LOOP_HZ[firmware]
    if rate_loop_divider(physics_dt, rate_hz) is None:
        allowed = ", ".join(f"{v:.6g}" for v in allowed_physics_dts(rate_hz))
        raise ValueError(
            f"{physics_dt:g} s does not divide the {rate_hz:g} Hz rate loop of firmware "
            f"{firmware} (a whole number of physics steps per tick); allowed: {allowed}"
        )
