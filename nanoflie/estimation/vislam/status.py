"""The estimator's outcome as a result: initialised or not, lost for how long, and why.

:func:`estimator_status` reads the per-frame states the manager records
(:class:`~nanoflie.estimation.vislam.manager.FrameStats`) and returns the JSON block that
``metrics.json`` carries as ``estimator.status`` / ``initialised`` / ``lost_s``:

* ``status``: ``"ok"``; ``"not_initialised"`` (no map was ever built); ``"lost"`` (a lost
  episode longer than ``max_lost_s``, or lost at the end of the run).
* ``initialised`` (bool), ``t_initialised`` (s, the first pose, or None).
* ``lost_s``: the longest lost episode (s); ``lost_total_s``: all of them; ``lost_episodes``.
* ``reason``: one sentence for a status other than ``ok``; ``t_lost``: when the run was lost
  for good (lost at its end).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

MAX_LOST_S = 2.0  # a longer lost episode makes the run "lost"
# a tracked frame; "scale_pending": tracked in a map whose IMU scale is still pending (its poses
# are handed out when the scale comes, vislam/imu_scale.py)
_TRACKING = ("tracking", "initialised", "scale_pending")


def lost_episodes(stats: Sequence[Any]) -> list[tuple[float, float]]:
    """(t_lost, t_back) of each lost episode; the last one ends at the last frame if still lost.

    Frames that change nothing (rejected, without attitude, out of order) neither start nor end
    an episode.
    """
    episodes: list[tuple[float, float]] = []
    start: float | None = None
    t_last = None
    for s in stats:
        if s.state == "out_of_order":
            continue
        t_last = s.t
        if s.state == "lost" and start is None:
            start = s.t
        elif s.state in _TRACKING and start is not None:
            episodes.append((start, s.t))
            start = None
    if start is not None and t_last is not None:
        episodes.append((start, t_last))
    return episodes


def _not_initialised_reason(counts: dict, rejected: dict) -> str:
    frames = counts.get("frames", 0)
    bad = sum(v for k, v in rejected.items() if k != "no_motion")
    if frames == 0:
        return "no frames"
    if rejected.get("no_motion"):
        return (f"no motion, not initialised: the IMU shows a standstill between the frames of "
                f"each of the {rejected['no_motion']} candidate first maps")
    if bad >= frames:
        why = ", ".join(f"{k}: {v}" for k, v in sorted(rejected.items()))
        return f"never initialised: every frame was rejected ({why})"
    return (f"never initialised: {frames - bad} usable frames did not give a first map "
            f"({counts.get('init_attempts', 0)} attempts)")


def estimator_status(stats: Sequence[Any], counts: dict, rejected: dict,
                     max_lost_s: float = MAX_LOST_S) -> dict:
    """The outcome block (see the module docstring)."""
    t_init = next((s.t for s in stats if s.state in _TRACKING), None)
    episodes = lost_episodes(stats)
    durations = [b - a for a, b in episodes]
    out: dict = {
        "status": "ok",
        "initialised": t_init is not None,
        "t_initialised": t_init,
        "lost_s": float(max(durations, default=0.0)),
        "lost_total_s": float(sum(durations)),
        "lost_episodes": len(episodes),
        "max_lost_s": float(max_lost_s),
    }
    last = next((s.state for s in reversed(stats) if s.state != "out_of_order"), None)
    if t_init is None:
        out["status"] = "not_initialised"
        out["reason"] = _not_initialised_reason(counts, rejected)
    elif out["lost_s"] > max_lost_s:
        out["status"] = "lost"
        out["reason"] = f"lost track for {out['lost_s']:.1f} s (more than {max_lost_s:g} s)"
    elif last == "lost":
        out["status"] = "lost"
        out["reason"] = f"lost track at t = {episodes[-1][0]:.2f} s, to the end of the run"
    if last == "lost" and episodes:
        out["t_lost"] = float(episodes[-1][0])
    return out
