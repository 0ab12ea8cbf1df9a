"""Options of nanoflie.estimation.vislam, apart from the implementations."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from nanoflie.core.config import bounded

Rect = tuple[float, float, float, float]  # x0, y0, x1, y1 as fractions of width and height

R_CtoB_FORWARD = ((0.0, 0.0, 1.0), (-1.0, 0.0, 0.0), (0.0, -1.0, 0.0))


@dataclass(frozen=True)
class ScaleOptions:
    """How the first baseline gets its metric length."""

    method: Literal["baro", "fixed_baseline", "scene_depth", "imu"] = "baro"
    baseline_m: float = bounded(1.0, 0.01, 100.0, "fixed_baseline: length of the lift")
    scene_depth_m: float = bounded(2.5, 0.05, 100.0, "scene_depth: median depth of the map")
    baro_window_s: float = bounded(1.0, 0.01, 30.0, "averaging window of the altitudes")
    min_vertical_frac: float = bounded(0.3, 0.0, 1.0, "baro: |t_z| of the unit baseline needed")
    fallback: Literal["fixed_baseline", "scene_depth"] = "fixed_baseline"
    # imu: visual-inertial alignment after the first map (vislam/imu_scale.py); the first map
    # gets the fallback's scale until then
    imu_window_s: float = bounded(2.0, 0.1, 60.0, "imu: tracked span before the first try")
    imu_retry_s: float = bounded(0.5, 0.01, 60.0, "imu: time between tries")
    imu_max_wait_s: float = bounded(20.0, 0.1, 600.0, "imu: give up after (keep the fallback)")
    imu_node_dt_s: float = bounded(0.1, 0.0, 10.0, "imu: nodes at least this far apart")
    imu_acc_sigma: float = bounded(0.02, 1e-4, 10.0, "imu: accelerometer noise, m/s^2/sqrt(Hz)")
    imu_visual_sigma: float = bounded(0.01, 1e-5, 10.0, "imu: node position noise (map units)")
    imu_bias_sigma: float = bounded(0.2, 1e-4, 10.0, "imu: prior on the accel bias, m/s^2")
    imu_max_rel_std: float = bounded(0.05, 1e-4, 1.0, "imu: largest std of the scale, relative")
    imu_hold_poses: bool = True  # imu: no pose until the IMU gave the scale
    imu_emit_held: bool = True  # imu: the held poses handed out (late) once the scale comes
    imu_refine_s: float = bounded(
        0.0, 0.0, 600.0, "imu: re-scale the local map this often after the first scale (0: never)"
    )
    imu_refine_max_rel_std: float = bounded(0.1, 1e-4, 1.0, "imu: largest std of a re-scale")

    @property
    def restartable(self) -> bool:
        """Whether a new map can get its scale from any motion (not the start's lift)."""
        return self.method in ("imu", "scene_depth")


@dataclass(frozen=True)
class FeatureOptions:
    """FAST grid, pyramid and descriptor settings (thesis: about 650 corners per frame)."""

    grid_cols: int = bounded(8, 1, 64)
    grid_rows: int = bounded(6, 1, 64)
    cell_min: int = bounded(4, 0, 1000, "fewer corners in a cell: lower its threshold")
    cell_max: int = bounded(8, 1, 1000, "more: raise it; at most this many are kept")
    threshold_init: int = bounded(20, 1, 255)
    threshold_min: int = bounded(8, 1, 255)
    threshold_max: int = bounded(60, 1, 255)
    threshold_step: int = bounded(2, 1, 50)
    levels: int = bounded(2, 1, 4, "pyramid levels")
    scale: float = bounded(2.0, 1.2, 2.0, "pyramid scale factor")
    roll_step_deg: float = bounded(10.0, 0.0, 90.0, "descriptor steering step; 0: exact roll")
    blur_ksize: int = bounded(0, 0, 9, "Gaussian blur before FAST (0: none)")


@dataclass(frozen=True)
class StandstillOptions:
    block_s: float = bounded(0.1, 0.001, 10.0, "averaging block that removes the vibration")
    window_s: float = bounded(0.5, 0.01, 60.0, "window the block means must stay still over")
    gyro_std_deg_s: float = bounded(1.0, 0.0, 100.0, "largest std of the block-mean gyro")
    acc_std_m_s2: float = bounded(0.25, 0.0, 100.0, "largest std of the block-mean accel")
    gravity_tol_m_s2: float = bounded(0.5, 0.0, 10.0, "| |mean acc| - g | allowed")
    max_bias_deg_s: float = bounded(10.0, 0.0, 1000.0, "a larger mean rate is a rotation")


@dataclass(frozen=True)
class MapOptions:
    """Culling of landmarks (ratio of frames found in to frames predicted in view)."""

    cull_min_predicted: int = bounded(12, 1, 10000, "judge a landmark after this many frames")
    cull_min_found_ratio: float = bounded(0.25, 0.0, 1.0)
    cull_max_error_deg: float = bounded(1.0, 0.01, 90.0, "after BA, larger errors are culled")
    max_keyframes: int = bounded(200, 2, 100000, "oldest keyframes are dropped beyond this")


@dataclass(frozen=True)
class MatchOptions:
    """Acceptance of a match (256-bit descriptors)."""

    max_distance: int = bounded(70, 0, 256, "largest Hamming distance accepted")
    ratio: float = bounded(0.85, 0.0, 1.0, "best / second best must be under this (1: off)")
    mutual: bool = True


@dataclass(frozen=True)
class OptimiserOptions:
    """Windowed bundle adjustment."""

    enabled: bool = True
    window: int = bounded(6, 2, 50, "keyframes optimised")
    fixed_keyframes: int = bounded(2, 1, 10, "oldest keyframes of the window held fixed")
    min_observations: int = bounded(2, 2, 50, "a landmark needs this many in the window")
    max_nfev: int = bounded(20, 1, 1000)
    huber_deg: float = bounded(1.0, 0.001, 10.0, "Huber loss scale")
    rotation_prior_deg: float = bounded(0.5, 0.001, 90.0, "std of a keyframe rotation's prior")
    jacobian: Literal["analytic", "sparse_fd"] = "analytic"  # sparse_fd: jac_sparsity
    mode: Literal["thread", "deterministic", "inline"] = "deterministic"
    merge_after_frames: int = bounded(12, 1, 1000, "deterministic mode: merge this many later")
    init_iterations: int = bounded(30, 0, 1000, "two-view BA of the first map (0: none)")


@dataclass(frozen=True)
class PreprocessOptions:
    """Preprocessing of a 720x576 PAL frame; pixel figures scale with other sizes."""

    reject_corrupt: bool = True
    strip_left_px: int = bounded(14, 0, 200, "border strip examined at the left edge")
    strip_right_px: int = bounded(14, 0, 200)
    strip_top_px: int = bounded(7, 0, 200)
    strip_bottom_px: int = bounded(7, 0, 200)
    black_level_dn: int = bounded(20, 0, 255, "a border pixel above this is not black")
    max_nonblack_px: int = bounded(150, 0, 1_000_000, "more non-black border pixels: corrupt")
    border_margin_px: tuple[int, int, int, int] = (30, 30, 20, 20)  # l, r, t, b: no features
    occlusion: tuple[Rect, ...] = ((0.0, 0.0, 0.07, 0.36), (0.93, 0.0, 1.0, 0.36))
    deinterlace: Literal["bilinear", "nearest", "none"] = "bilinear"
    older_field: Literal["even", "odd"] = "even"


@dataclass(frozen=True)
class RansacOptions:
    """Iteration control shared by the RANSAC estimators."""

    confidence: float = bounded(0.99, 0.5, 0.999999, "p of eq. 4.2")
    max_iter: int = bounded(200, 1, 100000, "hypotheses at most")
    batch_size: int = bounded(16, 1, 4096, "hypotheses drawn and scored together")


@dataclass(frozen=True)
class RelativeTranslationOptions:
    """Two-point relative-translation RANSAC."""

    ransac: RansacOptions = field(default_factory=RansacOptions)
    min_parallax_deg: float = bounded(1.0, 0.0, 45.0, "pairs below carry no translation")
    min_inliers: int = bounded(8, 2, 100000, "inliers with parallax needed to succeed")
    refine: bool = bounded(True, doc="re-fit t to the inliers by SVD and re-select, up to 4 times")
    refine_rotation: bool = bounded(False, doc="then LM on R and t; use the result's R_C1toC0")
    prior_error_deg: float = bounded(0.0, 0.0, 20.0, "rotation prior error the samples allow")


@dataclass(frozen=True)
class AbsolutePoseOptions:
    """Two-point absolute-pose RANSAC with a P3P fallback."""

    ransac: RansacOptions = bounded(RansacOptions(max_iter=50), doc="two-point, with the prior")
    p3p_ransac: RansacOptions = bounded(RansacOptions(max_iter=200), doc="the P3P fallback")
    prior_error_deg: float = bounded(1.0, 0.0, 20.0, "rotation prior error the 2-pt stage allows")
    min_inliers: int = bounded(12, 3, 100000, "fewer with the prior: fall back to P3P")
    min_inlier_ratio: float = bounded(0.3, 0.0, 1.0, "smaller with the prior: P3P")
    p3p_fallback: bool = bounded(True, doc="try P3P when the rotation prior fails")
    p3p_min_z: float = bounded(0.2, 0.01, 1.0, "bearing z needed to be a P3P sample")
    refine: bool = bounded(True, doc="LM on rotation and position over the inliers")
    refine_iterations: int = bounded(8, 1, 100)


@dataclass(frozen=True)
class InitOptions:
    """First map from two frames (thesis: works about 9 times in 10)."""

    window_deg: float = bounded(6.0, 0.1, 90.0, "gate around the last seen bearing")
    min_disparity_deg: float = bounded(4.0, 0.1, 90.0, "median disparity needed")
    min_wait_s: float = bounded(0.0, 0.0, 120.0, "time after the reference frame, at least")
    min_tracked: int = bounded(40, 8, 10000, "fewer reference features seen: new reference")
    min_points: int = bounded(40, 8, 10000, "triangulated points needed")
    threshold_px: float = bounded(2.0, 0.1, 50.0, "RANSAC threshold, eq. 4.18")
    min_parallax_deg: float = bounded(1.0, 0.0, 45.0)
    # with the raw IMU fed: the first map's median parallax after de-rotating by the gyro's
    # rotation between its two frames (vislam/inertial.py); 0: no gate
    min_gyro_parallax_deg: float = bounded(1.0, 0.0, 45.0, "gyro-de-rotated parallax needed")
    match: MatchOptions = field(default_factory=lambda: MatchOptions(ratio=0.8))
    ransac: RelativeTranslationOptions = field(default_factory=RelativeTranslationOptions)


@dataclass(frozen=True)
class TrackOptions:
    """Frame tracking, keyframe decision, relocalisation."""

    window_deg: float = bounded(3.0, 0.1, 90.0, "gate around the predicted landmark bearing")
    local_keyframes: int = bounded(4, 1, 100, "landmarks of this many recent keyframes")
    threshold_px: float = bounded(2.5, 0.1, 50.0, "RANSAC threshold, eq. 4.18")
    min_inliers: int = bounded(20, 6, 10000, "fewer: tracking lost")
    velocity_damping: float = bounded(0.9, 0.0, 1.0, "constant-velocity prediction factor")
    kf_disparity_deg: float = bounded(4.0, 0.1, 90.0, "median disparity to the last keyframe")
    kf_min_tracked_frac: float = bounded(0.5, 0.0, 1.0, "of the last keyframe's landmarks")
    kf_min_interval_s: float = bounded(0.2, 0.0, 60.0)
    kf_emergency_inliers: int = bounded(
        40,
        0,
        100000,
        "fewer inliers and the map leaving the view: a keyframe at once, no interval (0: never)",
    )
    kf_min_inliers: int = bounded(120, 0, 100000, "fewer tracked: a keyframe (map too thin)")
    kf_min_interval_thin_s: float = bounded(1.0, 0.0, 60.0, "between keyframes for a thin map")
    triangulate_with: int = bounded(2, 1, 10, "previous keyframes matched for new landmarks")
    new_lm_window_deg: float = bounded(20.0, 0.1, 90.0, "largest parallax of a new landmark")
    new_lm_band_deg: float = bounded(0.5, 0.01, 10.0, "epipolar band of new-landmark matches")
    new_lm_min_parallax_deg: float = bounded(1.5, 0.0, 45.0)
    reloc_keyframes: int = bounded(12, 1, 1000, "relocalisation: recent keyframes searched")
    reloc_window_deg: float = bounded(25.0, 0.1, 180.0)
    max_frame_gap_s: float = bounded(0.5, 0.0, 600.0, "no frame for longer: a new segment")
    new_map_after_lost: int = bounded(20, 0, 100000, "lost frames in a row: new map (0: never)")
    match: MatchOptions = field(default_factory=MatchOptions)
    ransac: AbsolutePoseOptions = field(default_factory=AbsolutePoseOptions)


@dataclass(frozen=True)
class SlamOptions:
    """The whole pipeline; each stage has its own options."""

    preprocess: PreprocessOptions = field(default_factory=PreprocessOptions)
    features: FeatureOptions = field(default_factory=FeatureOptions)
    init: InitOptions = field(default_factory=InitOptions)
    track: TrackOptions = field(default_factory=TrackOptions)
    map: MapOptions = field(default_factory=MapOptions)
    optimiser: OptimiserOptions = field(default_factory=OptimiserOptions)
    scale: ScaleOptions = field(default_factory=ScaleOptions)
    capture_lag_s: float = bounded(0.021, 0.0, 1.0, "estimate: t_capture = t_receive - lag")
    use_frame_capture_time: bool = False  # trust CameraFrame.t_capture (recorded datasets)
    frame_period_s: float = bounded(0.04, 0.0, 1.0, "nominal; 0: no timestamp filter")
    timestamp_window: int = bounded(50, 1, 100000, "frames averaged by the timestamp filter")
    R_CtoB: tuple[tuple[float, float, float], ...] = R_CtoB_FORWARD
    p_CinB: tuple[float, float, float] = (0.0, 0.0, 0.0)
    anchor_p_BinW: tuple[float, float, float] | None = None
    anchor_yaw_deg: float | None = None
    rotation: Literal["prior", "gyro"] = "prior"  # the frame rotation's source (module doc)
