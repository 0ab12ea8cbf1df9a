"""Contract: the served sensors fly their pose sources through cflib, as in simulation.

A :class:`SimServer` (what ``nanoflie serve`` runs) serves hover_vislam (the PAL video and the
ground barometer) or hover_kinect (the depth stream) from a thread of the test process; the
client is ``nanoflie fly --vehicle udp://...`` in its own process, as a user runs it. The
VI-SLAM maps the frames read through the camera adapter with the IMU and barometer read
through cflib's logging, and must take over from the mocap bootstrap and hold the hover on its
own poses; the Kinect tracker must do the same on the depth stream. The missions are short
(the wall clock is real), so the bounds catch a pipeline that does not fly on its estimator,
not a small regression (the acceptance figures, 40 s within 1.5x of the in-process flight, are
measured by hand).
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import threading

import pytest

pytest.importorskip("cflib.crtp")

from hil_common import client_env, free_base_port  # noqa: E402

from nanoflie.scenario import load_scenario  # noqa: E402
from nanoflie.serve.server import SimServer  # noqa: E402
from nanoflie.wire.side_streams import PORT_OFFSETS  # noqa: E402

pytestmark = pytest.mark.system

# The SLAM's first keyframe at 1.4 s and its second 5 s later (after the lift has settled):
# it flies from about 7 s, so the hover starts at 8 s and lasts 6 s.
VISLAM = [
    "mission.takeoff.settle_s=4.0",
    "mission.segments=[{goal: [0.0, 0.0, 1.0], duration_s: 6.0, record: hover}]",
]
KINECT = [
    "mission.takeoff.settle_s=3.0",
    "mission.segments=[{goal: [0.0, 0.0, 1.0], duration_s: 6.0, record: hover}]",
]
RMSE_BOUND_CM = 15.0  # the in-process flights of these missions: about 6 (vislam), 4 (kinect)


def free_all_streams_port() -> int:
    """A CRTP port p with every side stream's port (PORT_OFFSETS) free on loopback."""
    return free_base_port(1, tuple(PORT_OFFSETS), (socket.SOCK_DGRAM, socket.SOCK_STREAM))


def served_flight(scenario: str, overrides: list[str], tmp_path) -> dict:
    """Serve ``scenario`` here, fly it from a ``nanoflie fly --vehicle`` process: its metrics."""
    srv = SimServer(load_scenario(scenario, overrides), port=free_all_streams_port()).start()
    stop = threading.Event()
    thread = threading.Thread(target=srv.run, args=(stop,), daemon=True)
    thread.start()
    out = tmp_path / "run"
    cmd = [
        sys.executable,
        "-m",
        "nanoflie.commands.cli",
        "fly",
        scenario,
        "--vehicle",
        srv.uri,
        "--out",
        str(out),
        "--no-figures",
        "--quiet",
        *(f"--set={s}" for s in overrides),
    ]
    try:
        env = client_env(str(tmp_path / "home"))
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=90.0, env=env)
    finally:
        stop.set()
        thread.join(5.0)
        srv.close()
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads((out / "metrics.json").read_text())


def test_served_hover_vislam_flies_on_the_slam(tmp_path, record_property):
    m = served_flight("hover_vislam", VISLAM, tmp_path)
    assert m["stable"], m.get("failure")
    assert not m["pose_loss"]["landed_blind"], m["pose_loss"]
    d = m["estimator"]["diagnostics"]
    slam = d["slam"]
    record_property("served_vislam", {"hover": m["hover"]["rmse_cm"], "slam": slam.get("scale")})
    assert slam["state"] == "tracking" and slam["lost_frames"] < 10
    assert slam["scale"]["method"] == "baro"  # the barometric baseline, with the ground baro
    assert abs(slam["scale"]["dz_baro_m"] - 1.0) < 0.2  # the lift, from the floor to 1 m
    # the controller flew on the SLAM's predictions (100 Hz) through the hover
    assert d["prediction"]["predicted"] >= 0.8 * 100 * 6.0
    assert d["worker"]["before_start"] > 0  # frames before the first keyframe were not fed
    assert m["hover"]["rmse_cm"]["xyz"] < RMSE_BOUND_CM


def test_served_hover_kinect_flies_on_the_tracker(tmp_path, record_property):
    m = served_flight("hover_kinect", KINECT, tmp_path)
    assert m["stable"], m.get("failure")
    assert not m["pose_loss"]["landed_blind"], m["pose_loss"]
    d = m["estimator"]["diagnostics"]
    record_property("served_kinect", {"hover": m["hover"]["rmse_cm"], "det": d["detection"]})
    assert d["background_frames"] == 45  # learnt before the take-off
    assert d["detection"]["rate"] > 0.9
    assert d["predicted_poses"] >= 0.5 * 100 * 6.0  # the filter's 100 Hz predictions
    assert d["filtered"]["rmse_cm"]["xyz"] < 10.0
    assert m["hover"]["rmse_cm"]["xyz"] < RMSE_BOUND_CM
