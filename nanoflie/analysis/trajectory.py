"""Timestamped pose trajectories: TUM and EuRoC file I/O, association and interpolation.

A :class:`Trajectory` holds times ``t`` (s), positions ``p_BinW`` (m) and orientations
``q_WtoB_wxyz`` (MuJoCo's w, x, y, z order). Two file formats are read and written:

- TUM (``t tx ty tz qx qy qz qw``, one pose a line, ``#`` comments), as evo and the TUM RGB-D
  tools read it. Note the quaternion order: x, y, z, w in the file, w, x, y, z in memory.
- EuRoC ground truth (``state_groundtruth_estimate0/data.csv``): integer nanosecond
  timestamps, position, quaternion w, x, y, z, velocity, gyro bias and accelerometer bias.

Floats are written with Python's shortest round-trip representation, so a file read back
gives the very same numbers.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np

from nanoflie.core.config import short_repr
from nanoflie.core.errors import NanoflieError, ScenarioError
from nanoflie.core.geometry.rotation import slerp

__all__ = [
    "Trajectory",
    "TrajectoryError",
    "EurocState",
    "write_tum",
    "read_tum",
    "write_euroc_groundtruth",
    "read_euroc_groundtruth",
    "associate",
    "interpolate",
    "slerp",
]

PathLike = str | os.PathLike

_TUM_FIELDS = "t tx ty tz qx qy qz qw"
_EUROC_HEADER = (
    "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], "
    "q_RS_z [], v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], b_w_RS_S_x [rad s^-1], "
    "b_w_RS_S_y [rad s^-1], b_w_RS_S_z [rad s^-1], b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], "
    "b_a_RS_S_z [m s^-2]"
)


class TrajectoryError(NanoflieError, ValueError):
    """A trajectory is inconsistent (shapes, non-finite values, times out of range)."""


def _frozen_array(x: np.ndarray, shape_tail: tuple[int, ...], name: str) -> np.ndarray:
    a = np.array(x, dtype=float, copy=True)
    if a.ndim != 1 + len(shape_tail) or a.shape[1:] != shape_tail:
        want = "(N" + "".join(f", {n}" for n in shape_tail) + ")"
        raise TrajectoryError(f"{name} must have shape {want}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise TrajectoryError(f"{name} contains NaN or inf; drop invalid poses before building")
    a.setflags(write=False)
    return a


@dataclasses.dataclass(frozen=True)
class Trajectory:
    """Poses of body B in world W at times ``t``.

    Attributes:
        t: (N,) seconds, non-decreasing.
        p: (N, 3) position p_BinW in metres.
        q_wxyz: (N, 4) orientation q_WtoB in w, x, y, z order.

    The arrays are copied and made read-only.
    """

    t: np.ndarray
    p: np.ndarray
    q_wxyz: np.ndarray

    def __post_init__(self) -> None:
        t = _frozen_array(self.t, (), "t")
        p = _frozen_array(self.p, (3,), "p")
        q = _frozen_array(self.q_wxyz, (4,), "q_wxyz")
        if not (len(t) == len(p) == len(q)):
            raise TrajectoryError(
                f"t, p and q_wxyz need the same length, got {len(t)}, {len(p)}, {len(q)}"
            )
        if len(t) > 1 and np.any(np.diff(t) < 0):
            raise TrajectoryError("timestamps t must be non-decreasing; sort the poses first")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "p", p)
        object.__setattr__(self, "q_wxyz", q)

    def __len__(self) -> int:
        return len(self.t)

    def subset(self, idx: np.ndarray) -> Trajectory:
        """The poses at integer indices (or boolean mask) ``idx``."""
        return Trajectory(self.t[idx], self.p[idx], self.q_wxyz[idx])

    @staticmethod
    def empty() -> Trajectory:
        return Trajectory(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 4)))


# ----------------------------------------------------------------------------- TUM


def write_tum(path: PathLike, traj: Trajectory) -> Path:
    """Write ``traj`` as a TUM file ``t tx ty tz qx qy qz qw``; returns the path."""
    path = Path(path)
    q_xyzw = traj.q_wxyz[:, [1, 2, 3, 0]]
    rows = np.column_stack([traj.t, traj.p, q_xyzw])
    lines = [" ".join(repr(float(v)) for v in row) for row in rows]
    path.write_text("".join(line + "\n" for line in lines))
    return path


def _parse_numbers(line: str, sep: str | None, n: int, path: Path, lineno: int, fmt: str):
    parts = [s.strip() for s in (line.split(sep) if sep else line.split())]
    if len(parts) != n:
        raise ScenarioError(
            f"line {lineno}: expected {n} numbers '{fmt}', got {len(parts)}: "
            f"{short_repr(line.strip())}",
            file=str(path),
        )
    try:
        values = [float(s) for s in parts]
    except ValueError:
        raise ScenarioError(
            f"line {lineno}: not a number in {short_repr(line.strip())}; expected '{fmt}'",
            file=str(path),
        ) from None
    if not all(np.isfinite(values)):
        raise ScenarioError(
            f"line {lineno}: NaN or inf in {short_repr(line.strip())}", file=str(path)
        )
    return parts, values


def read_text_lines(path: Path, what: str) -> str:
    """The text of a csv or trajectory file, or a :class:`ScenarioError` naming it."""
    try:
        return path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(f"cannot read {what}: {exc.strerror}", file=str(path)) from exc
    except UnicodeDecodeError as exc:
        raise ScenarioError(
            f"cannot read {what}: not UTF-8 text (byte {exc.start}); is it a binary file?",
            file=str(path),
        ) from None


INT64_MAX = 2**63 - 1


def check_stamp_ns(stamp: int, previous: int | None, path: Path, lineno: int) -> None:
    """A timestamp in int64 nanoseconds, not earlier than the ``previous`` one."""
    if not -INT64_MAX - 1 <= stamp <= INT64_MAX:
        raise ScenarioError(
            f"line {lineno}: timestamp {short_repr(stamp)} does not fit int64 nanoseconds",
            file=str(path),
        )
    if previous is not None and stamp < previous:
        raise ScenarioError(
            f"line {lineno}: timestamp {stamp} is earlier than the previous one", file=str(path)
        )


def read_tum(path: PathLike) -> Trajectory:
    """Read a TUM file; ``#`` comments and blank lines are skipped.

    Raises:
        ScenarioError: naming the file and the line when a line is not 8 finite numbers or the
            timestamps go backwards.
    """
    path = Path(path)
    text = read_text_lines(path, "TUM trajectory")
    rows: list[list[float]] = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        _, values = _parse_numbers(s, None, 8, path, lineno, _TUM_FIELDS)
        if rows and values[0] < rows[-1][0]:
            raise ScenarioError(
                f"line {lineno}: timestamp {values[0]} is earlier than the previous one "
                f"{rows[-1][0]}; TUM files must be sorted by time",
                file=str(path),
            )
        rows.append(values)
    if not rows:
        return Trajectory.empty()
    a = np.asarray(rows)
    return Trajectory(a[:, 0], a[:, 1:4], a[:, [7, 4, 5, 6]])


# ----------------------------------------------------------------------------- EuRoC


@dataclasses.dataclass(frozen=True)
class EurocState:
    """EuRoC ground-truth state: a trajectory plus velocity and IMU biases.

    Attributes:
        traj: poses; ``traj.t`` in seconds (the file holds integer nanoseconds).
        v: (N, 3) velocity in W, m/s.
        bw: (N, 3) gyro bias, rad/s.
        ba: (N, 3) accelerometer bias, m/s^2.
        t_ns: (N,) the integer nanosecond timestamps, exact.
    """

    traj: Trajectory
    v: np.ndarray
    bw: np.ndarray
    ba: np.ndarray
    t_ns: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.traj)
        for name in ("v", "bw", "ba"):
            a = _frozen_array(getattr(self, name), (3,), name)
            if len(a) != n:
                raise TrajectoryError(f"{name} has {len(a)} rows, the trajectory {n}")
            object.__setattr__(self, name, a)
        t_ns = np.array(self.t_ns, dtype=np.int64, copy=True)
        if t_ns.shape != (n,):
            raise TrajectoryError(f"t_ns must have shape ({n},), got {t_ns.shape}")
        t_ns.setflags(write=False)
        object.__setattr__(self, "t_ns", t_ns)

    @staticmethod
    def from_trajectory(
        traj: Trajectory,
        v: np.ndarray | None = None,
        bw: np.ndarray | None = None,
        ba: np.ndarray | None = None,
    ) -> EurocState:
        """Wrap ``traj``; missing velocity and biases are zeros, t_ns is t rounded to ns."""
        n = len(traj)
        z = np.zeros((n, 3))
        t_ns = np.rint(traj.t * 1e9).astype(np.int64)
        return EurocState(
            traj,
            z if v is None else v,
            z if bw is None else bw,
            z if ba is None else ba,
            t_ns,
        )


def write_euroc_groundtruth(path: PathLike, state: EurocState) -> Path:
    """Write a EuRoC ``state_groundtruth_estimate0/data.csv``; returns the path."""
    path = Path(path)
    tr = state.traj
    lines = [_EUROC_HEADER]
    for i in range(len(tr)):
        vals = [*tr.p[i], *tr.q_wxyz[i], *state.v[i], *state.bw[i], *state.ba[i]]
        lines.append(",".join([str(int(state.t_ns[i]))] + [repr(float(v)) for v in vals]))
    path.write_text("\n".join(lines) + "\n")
    return path


def read_euroc_groundtruth(path: PathLike) -> EurocState:
    """Read a EuRoC ground-truth CSV (17 comma-separated columns, ``#`` header).

    Raises:
        ScenarioError: naming the file and the line for a malformed row.
    """
    path = Path(path)
    text = read_text_lines(path, "EuRoC ground truth")
    fmt = "timestamp_ns, px, py, pz, qw, qx, qy, qz, vx, vy, vz, bwx, bwy, bwz, bax, bay, baz"
    t_ns: list[int] = []
    rows: list[list[float]] = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts, values = _parse_numbers(s, ",", 17, path, lineno, fmt)
        try:
            stamp = int(parts[0])
        except ValueError:
            raise ScenarioError(
                f"line {lineno}: timestamp {short_repr(parts[0])} is not an integer in nanoseconds",
                file=str(path),
            ) from None
        check_stamp_ns(stamp, t_ns[-1] if t_ns else None, path, lineno)
        t_ns.append(stamp)
        rows.append(values)
    a = np.asarray(rows, dtype=float).reshape(-1, 17)
    ns = np.asarray(t_ns, dtype=np.int64)
    traj = Trajectory(ns * 1e-9, a[:, 1:4], a[:, 4:8])
    return EurocState(traj, a[:, 8:11], a[:, 11:14], a[:, 14:17], ns)


# ----------------------------------------------------------------------------- time


def associate(a: Trajectory, b: Trajectory, max_dt: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """Pair poses of ``a`` and ``b`` by nearest timestamp, within ``max_dt`` seconds.

    Each pose of the shorter trajectory (``a`` on a tie) is matched to the nearest pose of the
    longer one (the earlier one on an exact tie) and kept when ``|dt| <= max_dt``; this is the
    rule evo's ``associate_trajectories`` uses, so ATE values agree with ``evo_ape``.

    Returns:
        (idx_a, idx_b): integer index arrays of equal length, in increasing time.
    """
    if max_dt < 0:
        raise TrajectoryError(f"max_dt must be >= 0, got {max_dt}")
    swap = len(a) > len(b)
    short, long_ = (b, a) if swap else (a, b)
    if len(short) == 0 or len(long_) == 0:
        e = np.zeros(0, dtype=int)
        return e, e
    ts, tl = short.t, long_.t
    # The same floating-point comparisons as evo, so that edge pairs at |dt| == max_dt agree.
    in_range = (ts >= tl[0] - max_dt) & (ts <= tl[-1] + max_dt)
    hi = np.minimum(np.searchsorted(tl, ts, side="right"), len(tl) - 1)
    d_hi = tl[hi] - ts
    d_lo = np.where(hi > 0, ts - tl[np.maximum(hi - 1, 0)], np.inf)
    take_hi = (d_hi <= max_dt) & (d_hi < d_lo)
    take_lo = ~take_hi & (d_lo <= max_dt) & (d_lo <= d_hi)
    ok = in_range & (take_hi | take_lo)
    i_short = np.nonzero(ok)[0]
    i_long = np.where(take_hi, hi, hi - 1)[ok]
    return (i_long, i_short) if swap else (i_short, i_long)


def interpolate(traj: Trajectory, t: np.ndarray | float) -> Trajectory:
    """Resample ``traj`` at times ``t``: linear in position, slerp in rotation.

    Raises:
        TrajectoryError: if any time lies outside ``[traj.t[0], traj.t[-1]]``.
    """
    tq = np.atleast_1d(np.asarray(t, dtype=float))
    if len(traj) == 0:
        raise TrajectoryError("cannot interpolate an empty trajectory")
    if tq.size and (tq.min() < traj.t[0] or tq.max() > traj.t[-1]):
        raise TrajectoryError(
            f"query times [{tq.min()}, {tq.max()}] leave the trajectory's span "
            f"[{traj.t[0]}, {traj.t[-1]}]; clip them first"
        )
    if len(traj) == 1:
        n = len(tq)
        return Trajectory(tq, np.repeat(traj.p, n, 0), np.repeat(traj.q_wxyz, n, 0))
    i1 = np.clip(np.searchsorted(traj.t, tq, side="right"), 1, len(traj) - 1)
    i0 = i1 - 1
    dt = traj.t[i1] - traj.t[i0]
    u = np.where(dt > 0, (tq - traj.t[i0]) / np.where(dt > 0, dt, 1.0), 0.0)
    p = traj.p[i0] + u[:, None] * (traj.p[i1] - traj.p[i0])
    q = slerp(traj.q_wxyz[i0], traj.q_wxyz[i1], u)
    return Trajectory(tq, p, q)
