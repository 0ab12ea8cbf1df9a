"""Trajectory I/O (TUM, EuRoC), association and interpolation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from nanoflie.analysis.trajectory import (
    EurocState,
    Trajectory,
    TrajectoryError,
    associate,
    interpolate,
    read_euroc_groundtruth,
    read_tum,
    write_euroc_groundtruth,
    write_tum,
)
from nanoflie.core.errors import ScenarioError

pytestmark = pytest.mark.unit

finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False, width=64)


def _yaw_quat(yaw: np.ndarray) -> np.ndarray:
    yaw = np.asarray(yaw, dtype=float)
    return np.column_stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)])


@st.composite
def trajectories(draw, min_size: int = 0, max_size: int = 30) -> Trajectory:
    n = draw(st.integers(min_size, max_size))
    t = np.sort(draw(arrays(float, n, elements=st.floats(0, 1e5, width=64))))
    p = draw(arrays(float, (n, 3), elements=finite))
    q = draw(arrays(float, (n, 4), elements=st.floats(-1, 1, width=64)))
    return Trajectory(t, p, q)


@settings(max_examples=40, deadline=None)
@given(traj=trajectories())
def test_tum_round_trip_is_exact(tmp_path_factory, traj):
    path = tmp_path_factory.mktemp("tum") / "x.tum"
    back = read_tum(write_tum(path, traj))
    np.testing.assert_array_equal(back.t, traj.t)
    np.testing.assert_array_equal(back.p, traj.p)
    np.testing.assert_array_equal(back.q_wxyz, traj.q_wxyz)


def test_tum_file_has_xyzw_order(tmp_path):
    traj = Trajectory([1.5], [[1.0, 2.0, 3.0]], [[0.1, 0.2, 0.3, 0.4]])
    line = write_tum(tmp_path / "a.tum", traj).read_text().split()
    assert [float(v) for v in line] == [1.5, 1.0, 2.0, 3.0, 0.2, 0.3, 0.4, 0.1]


def test_tum_skips_comments_and_blank_lines(tmp_path):
    path = tmp_path / "c.tum"
    path.write_text("# t tx ty tz qx qy qz qw\n\n0 1 2 3 0 0 0 1\n  \n1 1 2 3 0 0 0 1\n")
    traj = read_tum(path)
    assert len(traj) == 2
    np.testing.assert_array_equal(traj.q_wxyz[0], [1, 0, 0, 0])


@pytest.mark.parametrize(
    ("bad", "what"),
    [
        ("1 2 3 4 5 6 7", "expected 8 numbers"),
        ("1 2 3 4 5 6 7 x", "not a number"),
        ("1 2 3 nan 0 0 0 1", "NaN"),
        ("-5 0 0 0 0 0 0 1", "earlier than the previous"),
    ],
)
def test_malformed_tum_line_names_file_and_line(tmp_path, bad, what):
    path = tmp_path / "bad.tum"
    path.write_text("# header\n0 0 0 0 0 0 0 1\n" + bad + "\n")
    with pytest.raises(ScenarioError) as info:
        read_tum(path)
    msg = str(info.value)
    assert "line 3" in msg
    assert str(path) in msg
    assert what in msg


def test_missing_tum_file_is_a_scenario_error(tmp_path):
    with pytest.raises(ScenarioError, match="cannot read"):
        read_tum(tmp_path / "nope.tum")


@settings(max_examples=25, deadline=None)
@given(traj=trajectories(min_size=1), seed=st.integers(0, 2**32 - 1))
def test_euroc_round_trip(tmp_path_factory, traj, seed):
    rng = np.random.default_rng(seed)
    n = len(traj)
    # EuRoC stores integer nanoseconds: build the trajectory on the ns grid.
    t_ns = np.sort(rng.integers(0, 10**15, n))
    traj = Trajectory(t_ns * 1e-9, traj.p, traj.q_wxyz)
    state = EurocState(
        traj, rng.normal(size=(n, 3)), rng.normal(size=(n, 3)), rng.normal(size=(n, 3)), t_ns
    )
    path = tmp_path_factory.mktemp("euroc") / "data.csv"
    back = read_euroc_groundtruth(write_euroc_groundtruth(path, state))
    np.testing.assert_array_equal(back.t_ns, t_ns)
    np.testing.assert_array_equal(back.traj.p, traj.p)
    np.testing.assert_array_equal(back.traj.q_wxyz, traj.q_wxyz)
    for name in ("v", "bw", "ba"):
        np.testing.assert_array_equal(getattr(back, name), getattr(state, name))


def test_euroc_reads_published_layout(tmp_path):
    path = tmp_path / "data.csv"
    path.write_text(
        "#timestamp, p_RS_R_x [m], p_RS_R_y [m], ...\n"
        "1403636580838555648,4.688319,-1.786938,0.783338,0.534108,-0.153029,-0.827383,"
        "-0.082152,-0.027876,0.033207,0.800006,-0.003172,0.021267,0.078502,-0.025266,"
        "0.136696,0.075593\n"
    )
    st_ = read_euroc_groundtruth(path)
    assert st_.t_ns[0] == 1403636580838555648
    np.testing.assert_allclose(st_.traj.t[0], 1403636580.838555648)
    np.testing.assert_array_equal(st_.traj.q_wxyz[0], [0.534108, -0.153029, -0.827383, -0.082152])
    np.testing.assert_array_equal(st_.v[0], [-0.027876, 0.033207, 0.800006])
    np.testing.assert_array_equal(st_.ba[0], [-0.025266, 0.136696, 0.075593])


def test_euroc_bad_row_names_line(tmp_path):
    path = tmp_path / "data.csv"
    path.write_text("#ts\n1.5," + ",".join(["0"] * 16) + "\n")
    with pytest.raises(ScenarioError, match="line 2: timestamp '1.5' is not an integer"):
        read_euroc_groundtruth(path)


def test_trajectory_validates_shapes_and_order():
    with pytest.raises(TrajectoryError, match=r"p must have shape \(N, 3\)"):
        Trajectory([0.0], [[0.0, 0.0]], [[1, 0, 0, 0]])
    with pytest.raises(TrajectoryError, match="same length"):
        Trajectory([0.0, 1.0], [[0, 0, 0]], [[1, 0, 0, 0]])
    with pytest.raises(TrajectoryError, match="non-decreasing"):
        Trajectory([1.0, 0.0], np.zeros((2, 3)), np.tile([1.0, 0, 0, 0], (2, 1)))
    traj = Trajectory([0.0], [[0, 0, 0]], [[1, 0, 0, 0]])
    with pytest.raises(ValueError):
        traj.p[0, 0] = 1.0  # read-only


def _brute_associate(ta, tb, max_dt):
    swap = len(ta) > len(tb)
    short, long_ = (tb, ta) if swap else (ta, tb)
    pairs = []
    for i, ts in enumerate(short):
        d = np.abs(long_ - ts)
        j = int(np.argmin(d))  # first minimum: the earlier one on a tie
        if d[j] <= max_dt:
            pairs.append((j, i) if swap else (i, j))
    return pairs


@settings(max_examples=60, deadline=None)
@given(
    ta=arrays(float, st.integers(0, 25), elements=st.integers(0, 200).map(lambda k: k * 0.01)),
    tb=arrays(float, st.integers(0, 25), elements=st.integers(0, 200).map(lambda k: k * 0.01)),
    max_dt=st.sampled_from([0.0, 0.005, 0.015, 0.035]),
)
def test_associate_matches_nearest_neighbour_rule(ta, tb, max_dt):
    ta, tb = np.unique(ta), np.unique(tb)
    a = Trajectory(ta, np.zeros((len(ta), 3)), np.zeros((len(ta), 4)))
    b = Trajectory(tb, np.zeros((len(tb), 3)), np.zeros((len(tb), 4)))
    ia, ib = associate(a, b, max_dt)
    assert list(zip(ia.tolist(), ib.tolist(), strict=True)) == _brute_associate(ta, tb, max_dt)
    assert np.all(np.abs(ta[ia] - tb[ib]) <= max_dt)


@settings(max_examples=40, deadline=None)
@given(
    ta=arrays(float, st.integers(1, 25), elements=st.integers(0, 50).map(lambda k: k * 0.01)),
    tb=arrays(float, st.integers(1, 25), elements=st.integers(0, 50).map(lambda k: k * 0.01)),
)
def test_associate_agrees_with_evo_even_on_duplicate_stamps(ta, tb):
    sync = pytest.importorskip("evo.core.sync")
    ta, tb = np.sort(ta), np.sort(tb)
    a = Trajectory(ta, np.zeros((len(ta), 3)), np.zeros((len(ta), 4)))
    b = Trajectory(tb, np.zeros((len(tb), 3)), np.zeros((len(tb), 4)))
    ia, ib = associate(a, b, 0.02)
    if len(ta) > len(tb):
        jb, ja = sync.matching_time_indices(tb, ta, 0.02)
    else:
        ja, jb = sync.matching_time_indices(ta, tb, 0.02)
    assert ia.tolist() == list(ja)
    assert ib.tolist() == list(jb)


def test_interpolate_linear_position_and_slerp_rotation():
    traj = Trajectory([0.0, 2.0], [[0, 0, 0], [2, 4, -2]], _yaw_quat(np.array([0.0, 1.2])))
    out = interpolate(traj, [0.0, 0.5, 1.0, 2.0])
    np.testing.assert_allclose(out.p, [[0, 0, 0], [0.5, 1, -0.5], [1, 2, -1], [2, 4, -2]])
    np.testing.assert_allclose(out.q_wxyz, _yaw_quat(np.array([0.0, 0.3, 0.6, 1.2])), atol=1e-12)


def test_interpolate_takes_shortest_arc():
    q1 = -_yaw_quat(np.array([0.4]))[0]  # same rotation, opposite sign
    traj = Trajectory([0.0, 1.0], np.zeros((2, 3)), np.vstack([_yaw_quat(np.array([0.0])), q1]))
    q = interpolate(traj, 0.5).q_wxyz[0]
    np.testing.assert_allclose(np.abs(q), np.abs(_yaw_quat(np.array([0.2]))[0]), atol=1e-12)


@settings(max_examples=30, deadline=None)
@given(traj=trajectories(min_size=2, max_size=15))
def test_interpolate_at_samples_reproduces_positions(traj):
    q = traj.q_wxyz + np.array([2.0, 0, 0, 0])  # keep away from zero norm
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    t = np.arange(len(traj), dtype=float)  # strictly increasing
    traj = Trajectory(t, traj.p, q)
    out = interpolate(traj, t)
    np.testing.assert_allclose(out.p, traj.p, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(np.abs(np.sum(out.q_wxyz * q, axis=1)), 1.0, atol=1e-9)


def test_interpolate_refuses_extrapolation():
    traj = Trajectory([0.0, 1.0], np.zeros((2, 3)), np.tile([1.0, 0, 0, 0], (2, 1)))
    with pytest.raises(TrajectoryError, match="leave the trajectory's span"):
        interpolate(traj, [1.5])
