"""Corrupt-frame detection on synthetically corrupted frames, de-interlacing, masks."""

from __future__ import annotations

import numpy as np
import pytest

from nanoflie.estimation.vislam.options import PreprocessOptions
from nanoflie.estimation.vislam.preprocess import Preprocessor, deinterlace, feature_mask
from nanoflie.sim.sensors.options import BorderOptions
from nanoflie.sim.sensors.pal_chain import border_mask, weave
from nanoflie.sim.sensors.pal_corruption import Corruption, apply_corruption

pytestmark = pytest.mark.unit

H, W = 576, 720


def _clean_frame(rng: np.random.Generator) -> np.ndarray:
    """A textured scene inside the PAL black border, with sensor-like noise."""
    img = rng.integers(40, 230, (H, W)).astype(np.uint8)
    img[~border_mask((H, W), BorderOptions())] = 0
    noisy = img.astype(np.int16) + np.rint(rng.normal(0, 0.8, (H, W))).astype(np.int16)
    return np.clip(noisy, 0, 255).astype(np.uint8)


CORRUPTIONS = [
    Corruption("row_shift", 200, H, shift_px=30),
    Corruption("row_shift", 100, H, shift_px=-25),
    Corruption("vertical_shift", 0, H, shift_px=20),
    Corruption("vertical_shift", 0, H, shift_px=-14),
    Corruption("contrast", 0, H, gain=0.5, offset_dn=40.0),
    Corruption("snow", 150, 300, gain=0.8, seed=5),
    Corruption("lost_rows", 300, H),
    Corruption("blue", 0, H),
]


@pytest.mark.parametrize("corruption", CORRUPTIONS, ids=lambda c: f"{c.kind}{c.shift_px}")
def test_corrupted_frames_are_rejected(corruption: Corruption) -> None:
    rng = np.random.default_rng(1)
    pre = Preprocessor()
    clean = _clean_frame(rng)
    assert not pre(clean).corrupt
    bad = apply_corruption(clean, corruption)
    result = pre(bad)
    assert result.corrupt and result.image is None
    assert pre.corrupt == 1 and pre.frames == 2


def test_no_false_alarms_on_clean_frames() -> None:
    rng = np.random.default_rng(2)
    pre = Preprocessor()
    for _ in range(20):
        assert not pre(_clean_frame(rng)).corrupt
    assert pre.corrupt == 0 and pre.frames == 20


def test_disabled_rejection_passes_everything() -> None:
    pre = Preprocessor(PreprocessOptions(reject_corrupt=False))
    bad = apply_corruption(_clean_frame(np.random.default_rng(3)), Corruption("blue", 0, H))
    assert not pre(bad).corrupt


def test_bilinear_deinterlace_rebuilds_the_older_field_from_the_newer() -> None:
    # a vertical gradient moving between the fields: the older (even) rows are stale
    rows = np.arange(H, dtype=np.float64)[:, None] * np.ones((1, W))
    newer_scene = (rows * 0.4).astype(np.uint8)
    older_scene = (rows * 0.4 + 20).astype(np.uint8)
    woven = weave(older_scene[0::2], newer_scene[1::2], "even")
    out = deinterlace(woven, "bilinear", older_parity=0)
    np.testing.assert_array_equal(out[1::2], woven[1::2])  # the newer field is kept
    interior = out[2:-2:2].astype(int) - newer_scene[2:-2:2].astype(int)
    assert np.abs(interior).max() <= 1  # linear scene: the mean of neighbours is exact
    assert np.abs(woven[2:-2:2].astype(int) - newer_scene[2:-2:2]).min() >= 19
    np.testing.assert_array_equal(out[0], woven[1])  # the first row has one neighbour


def test_nearest_and_odd_parity_and_none() -> None:
    rng = np.random.default_rng(4)
    frame = rng.integers(0, 255, (8, 6)).astype(np.uint8)
    near = deinterlace(frame, "nearest", older_parity=1)
    np.testing.assert_array_equal(near[1::2][:-1], frame[2::2])
    np.testing.assert_array_equal(near[-1], frame[-2])
    np.testing.assert_array_equal(near[0::2], frame[0::2])
    assert deinterlace(frame, "none", 0) is frame
    with pytest.raises(ValueError, match="allowed"):
        deinterlace(frame, "cubic", 0)


def test_feature_mask_excludes_border_and_motor_mounts() -> None:
    mask = feature_mask((H, W), PreprocessOptions())
    assert not mask[:20].any() and not mask[:, :30].any() and not mask[:, -30:].any()
    assert not mask[100, 40] and not mask[100, W - 40]  # the front motor mounts, top corners
    assert mask[H // 2, W // 2] and mask[100, W // 2]
