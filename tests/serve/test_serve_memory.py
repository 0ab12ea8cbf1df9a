"""``serve`` keeps no queue that nobody reads (issue "Hardening" 1: memory stays flat).

The served vehicle's state goes to clients through the CRTP peer and the side streams, read
straight from the simulation; the radio model's telemetry downlink, which the in-process
flight loop drains, has no reader in ``serve``. Left on, it grew by about 0.1 MB per second
of serving (5.7 MB in an idle minute, 30 MB in a minute of flood, while the sim caught up).
"""

from __future__ import annotations

import math

import pytest

from nanoflie.scenario import load_scenario
from nanoflie.serve.server import SimServer

pytestmark = pytest.mark.system


def test_served_vehicle_queues_no_unread_telemetry() -> None:
    with SimServer(load_scenario("hover_mocap"), port=0, realtime=False) as srv:
        srv.run(duration_s=1.0)
        assert srv.vehicle.t >= 1.0 - 1e-9
        for v in srv.vehicles:
            assert v.radio.downlink.sent == 0
            assert v.radio.downlink.next_arrival() == math.inf  # nothing waiting to be read
