"""Contract: a mocap outage on hardware gets the failsafe of a simulated flight.

A served hover_mocap (:class:`SimServer`, what ``nanoflie serve`` runs) blanks its mocap
stream for 1 s of its own clock while the vehicle hovers, flown through cflib by the one flight
loop (:func:`~nanoflie.flight.hil.fly_vehicle`). The served truth stream goes on, so the log shows
what the vehicle did: the host levelled it at the mean thrust, held, and took control back on the
first pose, as :mod:`tests.integration.test_failsafe` shows in simulation.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("cflib.crtp")

from hil_common import served  # noqa: E402

from nanoflie.flight.hil import HilOptions, fly_vehicle  # noqa: E402
from nanoflie.flight.outputs import compute_metrics  # noqa: E402
from nanoflie.hardware.crazyflie import CflibOptions  # noqa: E402
from nanoflie.scenario import load_scenario  # noqa: E402

pytestmark = pytest.mark.system

HOVER = [
    "mission.takeoff.ramp_s=1.5",
    "mission.takeoff.settle_s=2.0",
    "mission.segments=[{goal: [0.0, 0.0, 1.0], duration_s: 7.0, record: hover}]",
]
OUTAGE_S = (7.0, 8.0)  # on the server's clock: the client's hover runs from about 4 to 11 s


@pytest.fixture()
def outage_server():
    outage = f"pose_source.mocap.outages_s=[[{OUTAGE_S[0]}, {OUTAGE_S[1]}]]"
    with served(load_scenario("hover_mocap", [outage])) as srv:
        yield srv


def test_a_one_second_mocap_outage_is_held_level_on_hardware(outage_server, tmp_path):
    sc = load_scenario("hover_mocap", HOVER)
    opts = HilOptions(cflib=CflibOptions(cache_dir=str(tmp_path / "toc")))
    r = fly_vehicle(sc, outage_server.uri, seed=0, options=opts)
    m = compute_metrics(r)
    assert m["stable"], m.get("failure")
    loss = m["pose_loss"]
    assert loss["episodes"] == 1 and not loss["landed_blind"], r.pose_loss
    assert 1.0 <= loss["longest_s"] < 1.2  # from the last pose to the first one back
    t_lost, t_back, kind = r.pose_loss[0]
    assert kind == "held" and t_back is not None
    a = r.log.arrays()
    held = (a["t"] > t_lost) & (a["t"] < t_back)
    q = a["q_gt"][held]
    up_z = 1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2)
    assert np.degrees(np.arccos(np.clip(up_z, -1, 1))).max() < 10.0  # levelled
    assert np.max(np.abs(a["p_gt"][held, 2] - 1.0)) < 0.3  # the held thrust kept it up
    after = (a["t"] > t_back + 1.5) & (a["record"] == "hover")  # not the landing after it
    assert after.sum() > 100
    assert np.max(np.linalg.norm(a["p_gt"][after] - [0, 0, 1], axis=1)) < 0.25  # back over goal
