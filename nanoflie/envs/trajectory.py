"""``nanoflie/Trajectory-v0``: see :class:`TrajectoryEnv`."""

from __future__ import annotations

from nanoflie.envs.base import FlightEnv
from nanoflie.envs.docs import env_doc
from nanoflie.envs.tasks import TrajectoryTask


class TrajectoryEnv(FlightEnv):
    __doc__ = env_doc(
        "Track a figure eight: the goal moves along a lemniscate of Gerono in a horizontal plane.",
        """
    ``p_goal(t) = centre + (ax sin(w t + phi), ay sin(2 (w t + phi)), 0)`` with
    ``w = 2 pi / period_s`` (defaults: centre (0, 0, 1) m, ax 1 m, ay 0.5 m, period 10 s,
    phi 0 or uniform with ``random_phase``); the goal velocity is in the observation.
    """,
        env_id="nanoflie/Trajectory-v0",
        task_key="trajectory",
        start_near="the start of the figure eight",
    )

    task_class = TrajectoryTask
