"""Descriptor matching: ratio and mutual checks, predictive angular gating, IMU steering."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from nanoflie.core.geometry.camera_models import pal_fisheye_default
from nanoflie.estimation.vislam.features import (
    FeatureExtractor,
    camera_roll_deg,
    steering_angle_deg,
)
from nanoflie.estimation.vislam.matching import (
    gated_pairs,
    hamming,
    hamming_matrix,
    match_brute,
    match_gated,
)
from nanoflie.estimation.vislam.options import MatchOptions

pytestmark = pytest.mark.unit


def _unit(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    v[:, 2] = np.abs(v[:, 2]) + 0.5
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _flip_bits(rng: np.random.Generator, desc: np.ndarray, n_bits: int) -> np.ndarray:
    out = desc.copy()
    for row in out:
        for b in rng.choice(256, n_bits, replace=False):
            row[b // 8] ^= np.uint8(1 << (b % 8))
    return out


def test_hamming_matches_a_bit_count() -> None:
    rng = np.random.default_rng(0)
    a = rng.integers(0, 256, (20, 32), dtype=np.uint8)
    b = rng.integers(0, 256, (30, 32), dtype=np.uint8)
    ref = np.unpackbits(a[:, None, :] ^ b[None, :, :], axis=2).sum(axis=2)
    assert cv2.norm(a[0], b[0], cv2.NORM_HAMMING) == ref[0, 0]
    np.testing.assert_array_equal(hamming_matrix(a, b), ref)
    np.testing.assert_array_equal(hamming(a[:5], b[:5]), np.diag(ref[:5, :5]))


def test_brute_force_recovers_noisy_copies_and_rejects_ambiguous() -> None:
    rng = np.random.default_rng(1)
    train = rng.integers(0, 256, (200, 32), dtype=np.uint8)
    perm = rng.permutation(200)[:100]
    query = _flip_bits(rng, train[perm], 20)
    query[0] = train[perm[0]]
    train[perm[1]] = train[perm[0]]  # a duplicate: query 0 is ambiguous -> ratio test fails
    m = match_brute(query, train, MatchOptions(max_distance=60, ratio=0.8))
    assert 0 not in m.i
    assert len(m) >= 95
    np.testing.assert_array_equal(m.j, perm[m.i])


def test_mutual_check_keeps_one_of_two_queries_for_a_train_descriptor() -> None:
    rng = np.random.default_rng(2)
    train = rng.integers(0, 256, (50, 32), dtype=np.uint8)
    query = np.concatenate([_flip_bits(rng, train[:1], 5), _flip_bits(rng, train[:1], 15)])
    mutual = match_brute(query, train, MatchOptions(ratio=1.0, mutual=True))
    plain = match_brute(query, train, MatchOptions(ratio=1.0, mutual=False))
    assert list(plain.i) == [0, 1] and list(plain.j) == [0, 0]
    assert list(mutual.i) == [0]


def test_gating_never_compares_outside_the_window() -> None:
    rng = np.random.default_rng(3)
    f_t = _unit(rng, 600)
    f_pred = _unit(rng, 400)
    window = math.radians(4.0)
    qi, tj = gated_pairs(f_pred, f_t, window)
    angles = np.arccos(np.clip(np.sum(f_pred[qi] * f_t[tj], 1), -1, 1))
    assert np.all(angles < window)
    expected = np.count_nonzero(f_pred @ f_t.T > math.cos(window))
    assert len(qi) == expected
    # per-query windows
    w = np.full(400, window)
    w[:200] = math.radians(1.0)
    qi2, tj2 = gated_pairs(f_pred, f_t, w)
    angles2 = np.arccos(np.clip(np.sum(f_pred[qi2] * f_t[tj2], 1), -1, 1))
    assert np.all(angles2 < w[qi2]) and len(qi2) < len(qi)


def test_gated_matching_picks_the_right_one_of_identical_descriptors() -> None:
    """Repeated texture: identical descriptors, only the predicted bearing disambiguates."""
    rng = np.random.default_rng(4)
    f_t = _unit(rng, 300)
    desc_t = rng.integers(0, 256, (300, 32), dtype=np.uint8)
    desc_t[150:] = desc_t[:150]  # every descriptor appears twice, far apart on the sphere
    pred = f_t[:150] + rng.normal(0, 0.005, (150, 3))
    pred /= np.linalg.norm(pred, axis=1, keepdims=True)
    brute = match_brute(desc_t[:150], desc_t, MatchOptions())
    gated = match_gated(desc_t[:150], pred, desc_t, f_t, math.radians(3.0), MatchOptions())
    assert len(brute) == 0  # the ratio test rejects every ambiguous pair
    close = np.count_nonzero(np.arccos(np.clip(f_t[:150] @ f_t[150:].T, -1, 1))
                             < math.radians(3.0), axis=1)
    assert len(gated) >= 150 - np.count_nonzero(close)
    np.testing.assert_array_equal(gated.j, gated.i)
    assert gated.compared < 0.1 * gated.possible


def test_roll_steering_undoes_an_image_rotation() -> None:
    """A frame rotated by the camera roll matches with the IMU steering, not without."""
    rng = np.random.default_rng(5)
    img = cv2.GaussianBlur(rng.integers(0, 255, (576, 720)).astype(np.uint8), (0, 0), 2.0)
    img = cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX)
    cam = pal_fisheye_default()
    ref = FeatureExtractor(cam).extract(img, None, 0.0)
    roll = 30.0  # camera rolled +30 deg about z_C: the content turns by -30 deg in the image
    M = cv2.getRotationMatrix2D((359.5, 287.5), roll, 1.0)
    rot = cv2.warpAffine(img, M, (720, 576))
    back = cv2.invertAffineTransform(M)
    medians = {}
    for steer in (0.0, roll):
        feats = FeatureExtractor(cam).extract(rot, None, steer)
        uv = feats.uv @ back[:, :2].T + back[:, 2]
        d = np.linalg.norm(uv[:, None] - ref.uv[None], axis=2)
        near = d.min(axis=1) < 1.5
        medians[steer] = np.median(hamming(feats.desc[near], ref.desc[d.argmin(axis=1)[near]]))
    assert medians[roll] < 40 < medians[0.0]


def test_roll_of_the_camera_from_gravity() -> None:
    R_CtoB = np.array([[0.0, 0, 1], [-1, 0, 0], [0, -1, 0]])
    assert abs(camera_roll_deg(R_CtoB)) < 1e-9  # level, forward-looking
    c, s = math.cos(math.radians(20)), math.sin(math.radians(20))
    R_roll = np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])  # body roll +20 deg about x_B
    assert abs(abs(camera_roll_deg(R_roll @ R_CtoB)) - 20.0) < 1e-9
    assert steering_angle_deg(14.0, 10.0) == 350.0 and steering_angle_deg(-26.0, 10.0) == 30.0
