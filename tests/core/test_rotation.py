"""The shared rotation helpers: known answers and round trips against scipy."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from nanoflie.core.geometry.rotation import (
    R_to_quat,
    quat_from_rpy,
    quat_mul,
    quat_to_R,
    slerp,
    yaw_from_quat,
    yaw_from_R,
)

pytestmark = pytest.mark.unit

seeds = st.integers(0, 2**32 - 1)


def random_quat(seed: int) -> np.ndarray:
    q = np.random.default_rng(seed).normal(size=4)
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def scipy_rot(q_wxyz: np.ndarray) -> Rotation:
    w, x, y, z = q_wxyz
    return Rotation.from_quat([x, y, z, w])


@given(seeds)
def test_quat_to_R_is_scipys_matrix_and_R_to_quat_inverts_it(seed):
    q = random_quat(seed)
    R = quat_to_R(q)
    np.testing.assert_allclose(R, scipy_rot(q).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(R_to_quat(R), q, atol=1e-9)


def test_quat_to_R_maps_body_to_world():
    """q_WtoB of a 90 deg yaw: body x points along world y (v_W = R_BtoW v_B)."""
    R_BtoW = quat_to_R(np.array([math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)]))
    np.testing.assert_allclose(R_BtoW @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)


@given(seeds, seeds)
def test_quat_mul_composes_like_matrices(s1, s2):
    a, b = random_quat(s1), random_quat(s2)
    np.testing.assert_allclose(quat_to_R(quat_mul(a, b)), quat_to_R(a) @ quat_to_R(b), atol=1e-12)


@given(seeds, seeds, st.floats(0.0, 1.0))
def test_slerp_matches_scipy_and_takes_the_short_arc(s1, s2, u):
    q0, q1 = random_quat(s1), random_quat(s2)
    q = slerp(q0, -q1, u)  # the sign of q1 must not matter
    assert q.shape == (1, 4)
    r0, r1 = scipy_rot(q0), scipy_rot(q1)
    want = r0 * Rotation.from_rotvec(u * (r0.inv() * r1).as_rotvec())
    np.testing.assert_allclose(quat_to_R(q[0]), want.as_matrix(), atol=1e-9)


def test_slerp_endpoints_rows_and_identical_inputs():
    q0, q1 = random_quat(1), random_quat(2)
    out = slerp(np.stack([q0, q0]), np.stack([q1, q1]), np.array([0.0, 1.0]))
    np.testing.assert_allclose(out[0], q0, atol=1e-12)
    np.testing.assert_allclose(abs(out[1] @ q1), 1.0, atol=1e-12)
    np.testing.assert_allclose(slerp(q0, q0, 0.3)[0], q0, atol=1e-15)


@given(st.floats(-3.0, 3.0), st.floats(-1.5, 1.5), st.floats(-3.0, 3.0))
def test_quat_from_rpy_is_zyx_and_yaw_reads_back(roll, pitch, yaw):
    q = np.array(quat_from_rpy(roll, pitch, yaw))
    want = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
    np.testing.assert_allclose(quat_to_R(q), want, atol=1e-12)
    assert yaw_from_quat(q) == pytest.approx(yaw_from_R(quat_to_R(q)), abs=1e-12)
    assert math.cos(yaw_from_quat(q) - yaw) == pytest.approx(1.0)
