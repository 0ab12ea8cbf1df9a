"""Contract: the flight loop flies a served Crazyflie through cflib on the wall clock.

A :class:`SimServer` (what ``nanoflie serve`` runs) steps hover_mocap in a thread of the test
process on the standard ports (CRTP p, mocap p + 100, truth p + 200). The client is
``nanoflie fly --vehicle udp://...`` in its own process, as a user runs it. The mission is a
short hover (a 70 s hover takes 70 s of wall time), so the RMSE bound is loose: it catches a
loop that does not fly or does not hold the goal, not a small regression.
The link faults are in ``test_hil_faults.py``.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("cflib.crtp")


from hil_common import (  # noqa: E402
    SHORT_HOVER,
    THESIS_MOCAP_RMSE_CM,
    client_env,
)

from nanoflie.core.errors import ScenarioError  # noqa: E402
from nanoflie.flight.hil import HilOptions, stream_addresses  # noqa: E402
from nanoflie.scenario import load_scenario  # noqa: E402

pytestmark = pytest.mark.system


def rows_by_entity(path) -> dict[str, int]:
    """Rows per entity of a .rrd, read back with the rerun SDK."""
    from rerun.chunk import RrdReader

    rows: dict[str, int] = {}
    for chunk in RrdReader(path).stream().to_chunks():
        rows[str(chunk.entity_path)] = rows.get(str(chunk.entity_path), 0) + chunk.num_rows
    return rows


def test_stream_addresses_follow_the_uri():
    o = HilOptions()
    assert stream_addresses("udp://127.0.0.1:19850", o) == (
        ("127.0.0.1", 19950),
        ("127.0.0.1", 20050),
    )
    assert stream_addresses("udp://127.0.0.1:19850", HilOptions(truth_port=-1))[1] is None
    mocap, truth = stream_addresses("radio://0/80/2M", HilOptions(mocap_port=5000))
    assert mocap == ("127.0.0.1", 5000) and truth is None
    with pytest.raises(ScenarioError, match="mocap_port"):
        stream_addresses("radio://0/80/2M", o)


def test_cli_hover_through_cflib_and_its_latency(server, home, tmp_path, record_property):
    """``nanoflie fly --vehicle`` in its own process, as a user runs it."""
    sc = load_scenario("hover_mocap", SHORT_HOVER)
    out = tmp_path / "run"
    cmd = [
        sys.executable,
        "-m",
        "nanoflie.commands.cli",
        "fly",
        "hover_mocap",
        "--vehicle",
        server.uri,
        "--out",
        str(out),
        "--no-figures",
        "--quiet",
        "--rerun",
        str(tmp_path / "hil.rrd"),
        *(f"--set={s}" for s in SHORT_HOVER),
    ]
    env = client_env(home)
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=60.0, env=env)
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert (out / "ground_truth.tum").stat().st_size > 0
    assert metrics["stable"], metrics.get("failure")
    gt = np.loadtxt(out / "ground_truth.tum")
    t_hover = sc.duration_s - sc.mission.segments[0].duration_s
    hover = gt[(gt[:, 0] >= t_hover) & (gt[:, 0] < sc.duration_s)]  # before the landing
    assert len(hover) >= 0.9 * 100 * 2.0  # the 100 Hz truth stream reached the log
    assert np.all(hover[:, 3] > 0.8), "did not take off to the 1 m hover"
    rmse = metrics["hover"]["rmse_cm"]["xyz"]
    record_property("hil_short_hover_rmse_cm", rmse)
    assert rmse < 3.0 * THESIS_MOCAP_RMSE_CM
    diag = metrics["estimator"]["diagnostics"]
    lat = diag["latency"]
    record_property("hil_latency", lat)
    assert diag["ground_truth"] == "served truth stream"
    assert lat["link_one_way_ms"] is not None and lat["link_one_way_ms"] < 5.0  # loopback
    assert lat["pose_age_ms"]["p50"] >= sc.pose_source.mocap.lag_s * 1000.0 - 0.5
    assert lat["extra_pose_age_ms"]["p50"] < 10.0
    assert lat["setpoint_interval_ms"]["p50"] == pytest.approx(10.0, abs=1.0)
    assert diag["setpoints_sent"] >= 0.9 * 100 * sc.duration_s
    assert diag["telemetry"]["baro"] >= 0.8 * 10 * sc.duration_s  # the 10 Hz baro block
    rows = rows_by_entity(tmp_path / "hil.rrd")  # --rerun works with --vehicle
    assert rows["/world/vehicle"] == len(gt)
    assert rows["/baro/altitude"] >= 0.8 * 10 * sc.duration_s
