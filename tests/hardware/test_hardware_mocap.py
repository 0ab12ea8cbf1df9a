"""Mocap wire format, QTM body conversion and the logged-Euler quaternion."""

from __future__ import annotations

import math
import socket
import time

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from nanoflie.core.geometry.rotation import R_to_quat
from nanoflie.firmware.mahony import MahonyFilter, MahonyOptions
from nanoflie.hardware.crazyflie import (
    CflibOptions,
    check_link_budget,
    quat_from_logged_euler,
    requested_downlink_B_s,
)
from nanoflie.hardware.mocap import (
    WIRE_SIZE,
    UdpMocapSource,
    decode_sample,
    encode_sample,
    qtm_body_to_pose,
)

pytestmark = pytest.mark.unit

finite = st.floats(-1e6, 1e6, allow_nan=False)


def random_quat(seed: int) -> np.ndarray:
    q = np.random.default_rng(seed).standard_normal(4)
    q /= np.linalg.norm(q)
    return -q if q[0] < 0 else q


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


@given(st.integers(0, 2**32 - 1), finite, finite, st.lists(finite, min_size=3, max_size=3),
       st.integers(0, 2**31))
def test_wire_round_trip(seq, t, t_unix, p, qseed):
    q = random_quat(qseed)
    data = encode_sample(seq, t, t_unix, p, q)
    assert len(data) == WIRE_SIZE == 80
    s = decode_sample(data)
    assert (s.seq, s.t, s.t_unix) == (seq, t, t_unix)
    assert np.array_equal(s.p_BinW, p) and np.array_equal(s.q_WtoB_wxyz, q)


def test_malformed_datagrams_are_refused():
    good = encode_sample(1, 0.0, 0.0, [0, 0, 0], [1, 0, 0, 0])
    with pytest.raises(ValueError, match="bytes"):
        decode_sample(good[:-1])
    with pytest.raises(ValueError, match="magic"):
        decode_sample(b"XXXX" + good[4:])


@given(st.integers(0, 2**31))
def test_matrix_to_quat_round_trip(seed):
    q = random_quat(seed)
    assert np.allclose(R_to_quat(quat_to_matrix(q)), q, atol=1e-9)


def test_qtm_body_in_mm_column_major_and_nan_is_invalid():
    q = random_quat(7)
    R = quat_to_matrix(q)
    pose = qtm_body_to_pose((1000.0, -500.0, 250.0), R.T.reshape(-1), 1.0, 1.003)
    assert pose.valid and np.allclose(pose.p_BinW, [1.0, -0.5, 0.25])
    assert np.allclose(pose.q_WtoB_wxyz, q)
    lost = qtm_body_to_pose((math.nan,) * 3, [math.nan] * 9, 1.0, 1.003)
    assert not lost.valid


@given(st.floats(-80, 80), st.floats(-80, 80), st.floats(-179, 179))
def test_logged_euler_quaternion_inverts_the_firmware_euler(roll, pitch, yaw):
    q = quat_from_logged_euler(roll, pitch, yaw)
    f = MahonyFilter(MahonyOptions(0.8, 0.002))
    f.q0, f.q1, f.q2, f.q3 = (float(v) for v in q)
    r2, p2, y2 = f.euler_rpy_deg()
    assert (r2, p2) == (pytest.approx(roll, abs=1e-6), pytest.approx(pitch, abs=1e-6))
    assert math.remainder(y2 - yaw, 360.0) == pytest.approx(0.0, abs=1e-6)


def test_positive_logged_pitch_is_nose_up():
    q = quat_from_logged_euler(0.0, 10.0, 0.0)
    nose_W = quat_to_matrix(q) @ np.array([1.0, 0.0, 0.0])
    assert nose_W[2] > 0.1


def test_link_budget_warning(caplog):
    light = CflibOptions(attitude_period_ms=20, imu_period_ms=20, battery_period_ms=100)
    heavy = CflibOptions(attitude_period_ms=10, imu_period_ms=10, link_budget_B_s=3000.0)
    # attitude 17 B, IMU 29 B, battery 10 B per packet
    assert requested_downlink_B_s(light) == pytest.approx(17 * 50 + 29 * 50 + 10 * 10)
    with caplog.at_level("WARNING"):
        check_link_budget(light)
        assert not caplog.records
        check_link_budget(heavy)
    assert "link budget" in caplog.text and "Table 7.2" in caplog.text


def test_udp_source_subscribes_and_dates_by_the_sender_clock():
    server = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    server.bind(("127.0.0.1", 0))
    server.settimeout(2.0)
    with UdpMocapSource(*server.getsockname()) as src:
        _, addr = server.recvfrom(64)  # the subscription
        age = 0.050
        for seq in (0, 1, 3):  # sample 2 lost
            server.sendto(encode_sample(seq, 0.1 * seq, time.time() - age, [1, 2, 3],
                                        [1, 0, 0, 0]), addr)
        server.sendto(b"junk", addr)
        deadline = time.monotonic() + 2.0
        poses = []
        while len(poses) < 3 and time.monotonic() < deadline:
            poses += src.poses()
            time.sleep(0.005)
    server.close()
    assert len(poses) == 3 and src.lost == 1 and src.malformed == 1
    for p in poses:
        assert p.t_receive - p.t == pytest.approx(age, abs=0.01)
        assert p.valid and np.array_equal(p.p_BinW, [1, 2, 3])
