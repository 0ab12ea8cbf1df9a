"""``nanoflie/Hover-v0``: see :class:`HoverEnv`."""

from __future__ import annotations

from nanoflie.envs.base import FlightEnv
from nanoflie.envs.docs import env_doc
from nanoflie.envs.tasks import HoverTask


class HoverEnv(FlightEnv):
    __doc__ = env_doc(
        "Hover at a fixed goal: a Crazyflie with its onboard firmware holds ``config.hover.goal``.",
        """
    The vehicle starts in the air near the goal (default (0, 0, 1) m, the thesis's hover
    point, sec. 7.4) and must stay there; the observation carries the goal, so a policy can be
    trained for any goal.
    """,
        env_id="nanoflie/Hover-v0",
        task_key="hover",
        start_near="the goal",
    )

    task_class = HoverTask
