"""Options of nanoflie.sim.sensors, apart from the implementations."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from nanoflie.core.config import bounded
from nanoflie.core.errors import ScenarioError
from nanoflie.core.geometry.kinect_intrinsics import KinectIntrinsics

MJ_NGROUP = 6  # MJ_NGROUP: geom groups a camera can hide (tested against MuJoCo)
P_STANDARD_PA = 101325.0  # 760 mmHg, p0 of eq. 6.8
Osr = Literal[256, 512, 1024, 2048, 4096]
CONVERSION_S: dict[int, float] = {
    256: 0.00054,
    512: 0.00106,
    1024: 0.00208,
    2048: 0.00413,
    4096: 0.00822,
}


def snr_to_sigma_dn(snr_db: float) -> float:
    """Noise std in DN for a peak SNR over the 0..255 range (50 dB -> 0.806 DN)."""
    return 255.0 / 10.0 ** (snr_db / 20.0)


KINDS = ("row_shift", "vertical_shift", "contrast", "snow", "lost_rows", "blue")


@dataclass(frozen=True)
class ImuOptions:
    noise: bool = True
    gyro_density_deg_s_rthz: float = bounded(0.005, 0.0, 1.0)
    acc_density_ug_rthz: float = bounded(400.0, 0.0, 1e5)
    gyro_bias_std_deg_s: float = bounded(2.0, 0.0, 50.0, "per-flight zero-rate offset std")
    gyro_bias_walk_deg_s_rts: float = bounded(0.002, 0.0, 1.0)
    acc_bias_std_m_s2: float = bounded(0.05, 0.0, 2.0)
    vibration_acc_std_m_s2: float = bounded(0.05, 0.0, 5.0, "extra accel std at hover thrust")
    vibration_gyro_std_deg_s: float = bounded(0.3, 0.0, 50.0, "extra gyro std at hover thrust")


@dataclass(frozen=True)
class WeatherOptions:
    """Room pressure and temperature (docs/facts.md: 0.5-1.7 Pa/min drift, 5-25 Pa steps)."""

    sea_level_pa: float = bounded(P_STANDARD_PA, 80000.0, 110000.0)
    drift_min_pa_min: float = bounded(0.5, 0.0, 100.0, "slowest weather drift")
    drift_max_pa_min: float = bounded(1.7, 0.0, 100.0, "fastest weather drift")
    drift_segment_s: float = bounded(120.0, 1.0, 3600.0, "the drift rate changes this often")
    steps_per_min: float = bounded(0.1, 0.0, 60.0, "door and HVAC pressure steps")
    step_min_pa: float = bounded(5.0, 0.0, 500.0)
    step_max_pa: float = bounded(25.0, 0.0, 500.0)
    step_rise_s: float = bounded(1.0, 0.0, 60.0)
    temperature_c: float = bounded(22.0, -20.0, 50.0, "room temperature")
    temperature_drift_c_min: float = bounded(0.02, 0.0, 5.0, "largest temperature drift")

    def __post_init__(self) -> None:
        if self.drift_max_pa_min < self.drift_min_pa_min:
            raise ValueError("weather.drift_max_pa_min must be >= weather.drift_min_pa_min")
        if self.step_max_pa < self.step_min_pa:
            raise ValueError("weather.step_max_pa must be >= weather.step_min_pa")


@dataclass(frozen=True)
class ReferenceBaroOptions:
    """The static base-station Crazyflie on the floor (thesis sec. 6.6.5)."""

    enabled: bool = True
    osr: Osr = 4096
    height_m: float = bounded(0.01, -10.0, 100.0, "sensor height above the floor")
    offset_pa: float = bounded(0.0, -1000.0, 1000.0, "unit calibration offset")


@dataclass(frozen=True)
class BaroOptions:
    """The vehicle's MS5611 (``vehicle.baro``), its reference and the shared weather."""

    enabled: bool = True
    osr: Osr = 4096
    pressure_hz: float = bounded(90.0, 1.0, 200.0, "the thesis driver: 90 Hz")
    temperature_hz: float = bounded(10.0, 0.1, 100.0, "the thesis driver: 10 Hz")
    quantum_pa: float = bounded(1.0, 0.0, 100.0, "output resolution: 0.01 mbar")
    quantum_c: float = bounded(0.01, 0.0, 1.0, "output resolution")
    offset_pa: float = bounded(0.0, -1000.0, 1000.0, "unit calibration offset")
    site_asl_m: float = bounded(0.0, -500.0, 5000.0, "altitude of the room floor")
    wash_pa: float = bounded(15.0, 0.0, 500.0, "rotor-wash overpressure on the floor, hover")
    wash_height_m: float = bounded(0.08, 0.001, 5.0, "e-folding height of the wash")
    wash_turbulence: float = bounded(0.3, 0.0, 5.0, "wash std as a fraction of its mean")
    weather: WeatherOptions = field(default_factory=WeatherOptions)
    reference: ReferenceBaroOptions = field(default_factory=ReferenceBaroOptions)

    def __post_init__(self) -> None:
        busy = (self.pressure_hz + self.temperature_hz) * CONVERSION_S[self.osr]
        if busy > 1.0:
            raise ValueError(
                f"baro: {self.pressure_hz} + {self.temperature_hz} conversions/s at OSR "
                f"{self.osr} ({CONVERSION_S[self.osr] * 1e3:.2f} ms each) do not fit in a second"
            )


@dataclass(frozen=True)
class KinectNoiseOptions:
    """Options of :func:`apply_kinect_noise`; defaults follow docs/facts.md ("Kinect v1")."""

    intrinsics: KinectIntrinsics = field(default_factory=KinectIntrinsics)
    noise_model: Literal["nguyen", "constant", "none"] = "nguyen"
    nguyen_a_m: float = bounded(0.0012, 0.0, 0.1, "axial sigma = a + b (z - z0)^2 (Nguyen 2012)")
    nguyen_b_m: float = bounded(0.0019, 0.0, 0.1)
    nguyen_z0_m: float = bounded(0.4, 0.0, 2.0)
    disparity_sigma_px: float = bounded(1.0 / 6.0, 0.0, 2.0, "noise_model='constant' (SimKinect)")
    subpixel_steps: int = bounded(8, 1, 64, "disparity quantised in 1/subpixel_steps px")
    shift_sigma_px: float = bounded(0.5, 0.0, 3.0, "random pixel shift (ICL-NUIM / SimKinect)")
    window_px: int = bounded(9, 1, 31, "correlation window; thinner structures drop out")
    window_tolerance_px: float = bounded(1.0, 0.0, 20.0, "disparity range of one smooth surface")
    projector_shadows: bool = True
    projector_x_m: float = bounded(0.075, -0.2, 0.2, "projector position on the K x axis")
    shadow_tolerance_px: float = bounded(0.1, 0.0, 5.0)
    mocap_ir_interference: bool = False
    ir_blobs_per_frame: float = bounded(6.0, 0.0, 200.0, "mean of a Poisson count")
    ir_blob_radius_px: tuple[float, float] = (3.0, 25.0)

    def __post_init__(self) -> None:
        if self.window_px % 2 != 1:
            raise ScenarioError(
                f"window_px must be odd, got {self.window_px}", key="kinect.noise.window_px"
            )
        lo, hi = self.ir_blob_radius_px
        if not 0.0 < lo <= hi:
            raise ScenarioError(
                f"ir_blob_radius_px must be 0 < min <= max, got {self.ir_blob_radius_px}",
                key="kinect.noise.ir_blob_radius_px",
            )


@dataclass(frozen=True)
class NoiseOptions:
    """Sensor and link noise, as a peak signal-to-noise ratio on 8-bit values."""

    enabled: bool = True
    snr_db: float = bounded(50.0, 20.0, 90.0, doc="20 log10(255 / sigma); CCTV-class >= 50 dB")
    bank_frames: int = bounded(2, 1, 16, doc="noise frames pre-drawn by NoiseBank")

    @property
    def sigma_dn(self) -> float:
        return snr_to_sigma_dn(self.snr_db)


@dataclass(frozen=True)
class BorderOptions:
    """Where the sensor does not fill the PAL frame (thesis sec. 6.6.2), as fractions of it."""

    enabled: bool = True
    left_frac: float = bounded(0.03, 0.0, 0.3)
    right_frac: float = bounded(0.03, 0.0, 0.3)
    top_frac: float = bounded(0.02, 0.0, 0.3)
    bottom_frac: float = bounded(0.02, 0.0, 0.3)
    corner_radius_frac: float = bounded(0.0, 0.0, 0.5, doc="rounded corners, of the height")
    black_dn: int = bounded(0, 0, 64, doc="level of the unexposed border")


@dataclass(frozen=True)
class InterferenceOptions:
    """Motor noise on the video supply (thesis sec. 3.3.2, fig. 3.17b).

    It appears only when the camera is powered without the 5 V regulator; the thesis' final
    build had the regulator, so that is the default. Strength scales with the thrust fraction.
    """

    regulator: bool = True
    bars_at_full_thrust: float = bounded(8.0, 0.0, 50.0, doc="mean number of dark bars")
    bar_height_rows: tuple[int, int] = (4, 60)
    darkness_at_full_thrust: float = bounded(0.9, 0.0, 1.0, doc="fraction of light removed")
    shift_rows_at_full_thrust: float = bounded(6.0, 0.0, 50.0, doc="std of the vertical jump")
    min_thrust_frac: float = bounded(0.02, 0.0, 1.0, doc="below this the motors are off")


@dataclass(frozen=True)
class CorruptionOptions:
    """Rate and mix of corrupted frames.

    rate = clip(rate + rate_per_volt * max(vbat_nominal_v - vbat_v, 0), 0, rate_max). The weights
    need not sum to one.
    """

    enabled: bool = True
    rate: float = bounded(0.05, 0.0, 1.0, doc="probability a frame is corrupted, full battery")
    rate_per_volt: float = bounded(0.0, 0.0, 10.0, doc="added rate per volt under nominal")
    vbat_nominal_v: float = bounded(3.9, 2.5, 4.35)
    rate_max: float = bounded(0.2, 0.0, 1.0)
    weight_row_shift: float = bounded(0.35, 0.0, 1.0)
    weight_vertical_shift: float = bounded(0.15, 0.0, 1.0)
    weight_contrast: float = bounded(0.2, 0.0, 1.0)
    weight_snow: float = bounded(0.15, 0.0, 1.0)
    weight_lost_rows: float = bounded(0.1, 0.0, 1.0)
    weight_blue: float = bounded(0.05, 0.0, 1.0)
    px_per_us: float = bounded(13.5, 1.0, 100.0, doc="BT.601 samples at 13.5 MHz")
    sync_error_us: tuple[float, float] = (0.5, 3.0)
    vertical_shift_rows: tuple[int, int] = (2, 40)

    def __post_init__(self) -> None:
        if sum(self.weights) <= 0:
            raise ValueError("at least one corruption weight must be positive")

    @property
    def weights(self) -> tuple[float, ...]:
        return tuple(getattr(self, f"weight_{kind}") for kind in KINDS)


@dataclass(frozen=True)
class RemapOptions:
    """Resolution of the pinhole render and the antialiasing of the remap."""

    pinhole_scale: float = bounded(0.55, 0.2, 2.0, doc="pinhole focal / fisheye centre focal")
    supersample: float = bounded(1.5, 1.0, 3.0, doc="remap grid / output grid, per axis")
    margin_px: int = bounded(2, 0, 32, doc="extra pinhole pixels around the fisheye outline")
    max_incidence_deg: float = bounded(85.0, 10.0, 89.0, doc="widest view a pinhole may cover")


@dataclass(frozen=True)
class PalCameraOptions:
    """The PAL camera. Numbers: thesis sec. 3.3, 6.6.2, Table 7.3 (lag 21 +/- 11 ms)."""

    colour: bool = False
    fps: float = bounded(25.0, 1.0, 100.0, doc="interlaced frames per second")
    field_dt: float = bounded(0.020, 0.001, 0.1, doc="time between the two fields, s")
    older_field: Literal["even", "odd"] = "even"
    lag_mean_s: float = bounded(0.021, 0.0, 1.0)
    lag_std_s: float = bounded(0.011, 0.0, 1.0)
    lag_min_s: float = bounded(0.001, 0.0, 1.0)
    drop_prob: float = bounded(0.0, 0.0, 1.0, doc="probability a frame never arrives")
    artefacts: bool = True  # master switch: off gives clean woven frames (lag still applies)
    camera_file: str = ""  # a camera YAML with an FOV model; empty: pal_fisheye_default()
    znear_m: float = bounded(0.004, 1e-4, 1.0, doc="near clip plane of the render")
    msaa_samples: int = bounded(0, 0, 16, doc="render multisampling (costs about 2x at 4)")
    geom_groups: tuple[int, ...] = (0, 1, 2)  # MuJoCo geom groups drawn (its viewer default)
    skybox: bool = False  # a closed room hides it, and on a software renderer it costs ~40 %
    cull: bool = True  # skip geoms the camera cannot see (same image, less vertex work)
    # texture minification: "linear" is MuJoCo's trilinear; "nearest" samples the nearest mip
    # level only (about 10 % less CPU a frame on Mesa llvmpipe; PSNR 41 dB against "linear")
    mipmap: Literal["linear", "nearest"] = "linear"
    remap: RemapOptions = field(default_factory=RemapOptions)
    noise: NoiseOptions = field(default_factory=NoiseOptions)
    border: BorderOptions = field(default_factory=BorderOptions)
    interference: InterferenceOptions = field(default_factory=InterferenceOptions)
    corruption: CorruptionOptions = field(default_factory=CorruptionOptions)

    def __post_init__(self) -> None:
        bad = [g for g in self.geom_groups if not 0 <= g < MJ_NGROUP]
        if bad:
            raise ValueError(f"geom_groups {bad} out of range; allowed: 0..{MJ_NGROUP - 1}")
        if self.mipmap not in ("linear", "nearest"):
            raise ValueError(f"mipmap must be 'linear' or 'nearest', got {self.mipmap!r}")

    @property
    def older_parity(self) -> int:
        return 0 if self.older_field == "even" else 1


@dataclass(frozen=True)
class KinectRigOptions:
    """A rendered Kinect: noise, transport latency and whether to add noise at all."""

    noise: KinectNoiseOptions = field(default_factory=KinectNoiseOptions)
    latency_s: float = bounded(0.02, 0.0, 1.0, "capture to receive (thesis Table 7.5: ~20 ms)")
    add_noise: bool = True
