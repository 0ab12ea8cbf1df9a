"""VI-SLAM on a short rendered PAL sequence: initialisation by the lift, then tracking."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from nanoflie.analysis.metrics import ate
from nanoflie.analysis.trajectory import Trajectory
from nanoflie.estimation.vislam.manager import VisualInertialSlam
from nanoflie.estimation.vislam.options import OptimiserOptions, ScaleOptions, SlamOptions
from nanoflie.sim.vislam_scene import SequenceOptions, render_sequence, run_sequence

pytestmark = pytest.mark.flight

SEQ = SequenceOptions(duration_s=5.0, lift_s=1.5, speed=2.5, attitude_noise_deg=0.2)


@pytest.fixture(scope="module")
def sequence():
    return render_sequence(seed=3, options=SEQ)


def _slam(seq, **changes) -> VisualInertialSlam:
    base = SlamOptions()
    opts = dataclasses.replace(
        base,
        init=dataclasses.replace(base.init, min_wait_s=SEQ.hold_s + SEQ.lift_s),
        scale=ScaleOptions(method="fixed_baseline", baseline_m=SEQ.lift_m),
        optimiser=OptimiserOptions(mode="deterministic"),
        p_CinB=seq.p_CinB, anchor_p_BinW=(0.0, 0.0, SEQ.start_z_m), anchor_yaw_deg=0.0,
        **changes,
    )
    return VisualInertialSlam(seq.camera, opts, np.random.default_rng(7))


def _trajectories(seq, poses):
    t = np.array([pe.t for pe in poses])
    est = Trajectory(t, np.array([pe.p_BinW for pe in poses]),
                     np.array([pe.q_WtoB_wxyz for pe in poses]))
    tt = np.array([x[0] for x in seq.truth])
    gt = Trajectory(tt, np.array([x[1] for x in seq.truth]), np.array([x[2] for x in seq.truth]))
    return gt, est


def test_initialises_after_the_lift_and_tracks_every_later_frame(sequence) -> None:
    seq = sequence
    slam = _slam(seq, use_frame_capture_time=True)
    try:
        poses = run_sequence(slam, seq)
        summary = slam.summary()
    finally:
        slam.close()
    t_lift_end = 0.1 + SEQ.hold_s + SEQ.lift_s
    assert poses, summary
    assert t_lift_end <= poses[0].t < t_lift_end + 0.5
    clean_after = sum(1 for f in seq.frames if f.t_capture >= poses[0].t and not f.corrupt)
    assert len(poses) >= 0.95 * clean_after
    assert summary["corrupt"] == sum(f.corrupt for f in seq.frames)
    assert summary["keyframes"] >= 3 and summary["ba_runs"] >= 1
    gt, est = _trajectories(seq, poses)
    e_none = ate(gt, est, align="none", max_dt=1e-6)
    e_se3 = ate(gt, est, align="se3", max_dt=1e-6)
    e_sim3 = ate(gt, est, align="sim3", max_dt=1e-6)
    assert e_se3["n"] == len(poses)
    assert e_se3["rmse_cm"] < 3.0, e_se3
    assert e_none["rmse_cm"] < 6.0, e_none  # the anchor puts it in the world frame
    assert abs(1.0 / e_sim3["scale"] - 1.0) < 0.08, e_sim3
    frac = summary["gating_compared_frac"]
    assert frac is not None and frac < 0.1  # gating skips over 90 % of the pairs


def test_recovers_after_a_forced_loss(sequence) -> None:
    seq = sequence
    slam = _slam(seq, use_frame_capture_time=True)
    try:
        poses, lost_at = [], None
        att, k = seq.attitudes, 0
        for frame in seq.frames:
            while k < len(att) and att[k].t <= frame.t_receive:
                slam.feed_attitude(att[k])
                k += 1
            if slam.state == "tracking" and lost_at is None and frame.t_capture > 3.2:
                lost_at = frame.t_capture  # cover the lens for 0.4 s
            if lost_at is not None and frame.t_capture < lost_at + 0.4:
                covered = _clean_border(np.full_like(frame.image, 60))
                frame = dataclasses.replace(frame, image=covered)
            poses.extend(slam.feed_frame(frame))
        summary = slam.summary()
    finally:
        slam.close()
    assert lost_at is not None and summary["lost_frames"] >= 5
    after = [p for p in poses if p.t >= lost_at + 0.4]
    assert after and after[0].t < lost_at + 0.4 + 2.0
    assert summary["relocalisations"] >= 1


def _clean_border(image: np.ndarray) -> np.ndarray:
    out = image.copy()
    out[:, :14] = 0
    out[:, -14:] = 0
    out[:7] = 0
    out[-7:] = 0
    return out


def test_same_seed_same_poses(sequence) -> None:
    """Bundle adjustment runs on a thread, yet a run repeats bit for bit (deterministic merge)."""
    runs = []
    for _ in range(2):
        slam = _slam(sequence, use_frame_capture_time=True)
        try:
            runs.append(np.array([pe.p_BinW for pe in run_sequence(slam, sequence)]))
        finally:
            slam.close()
    assert runs[0].shape == runs[1].shape and len(runs[0]) > 30
    np.testing.assert_array_equal(runs[0], runs[1])
