"""``nanoflie/Waypoints-v0``: see :class:`WaypointsEnv`."""

from __future__ import annotations

from nanoflie.envs.base import FlightEnv
from nanoflie.envs.docs import env_doc
from nanoflie.envs.tasks import WaypointsTask


class WaypointsEnv(FlightEnv):
    __doc__ = env_doc(
        "Fly a circuit of waypoints: the goal moves on once the vehicle has stayed near it.",
        """
    The goal is ``config.waypoints.waypoints[i]``; after ``dwell_s`` (0.5 s) inside
    ``reach_radius_m`` (0.15 m) it moves to the next one (looping by default). With
    ``random_count > 0`` the waypoints are drawn per episode in the sample box.
    """,
        env_id="nanoflie/Waypoints-v0",
        task_key="waypoints",
        start_near="the first waypoint",
        reward_extra=", plus ``reach_bonus`` (5) when a waypoint is reached",
    )

    task_class = WaypointsTask
