"""The recorder writes ``depth0`` when the world has a Kinect (here on the ceiling)."""

from __future__ import annotations

import nanoflie  # noqa: F401  (sets MUJOCO_GL=egl before mujoco is imported)

# isort: split

import cv2
import numpy as np
import pytest
import yaml

import nanoflie.flight.sim as flight
from nanoflie.analysis.dataset import load_euroc
from nanoflie.commands.record import EurocRecorder
from nanoflie.pose_sources.mocap import MocapFlightSource
from nanoflie.scenario import load_scenario
from nanoflie.sim.sensors.kinect import add_kinect

pytestmark = pytest.mark.flight


class _MocapWithCeilingKinect:
    """Motion capture as the pose source, in a world that also has a ceiling Kinect."""

    @classmethod
    def prepare_mjcf(cls, scenario, root) -> None:
        add_kinect(root, "ceiling")

    def __new__(cls, ctx):
        return MocapFlightSource(ctx)


def test_depth_stream_is_recorded(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(flight, "source_factory", lambda kind: _MocapWithCeilingKinect)
    rec = EurocRecorder(tmp_path, seed=2, camera=False)
    flight.fly(load_scenario("hover_mocap"), seed=2, duration_s=1.0, observers=[rec])
    ds = load_euroc(tmp_path)
    assert ds.cam0 is None and ds.depth is not None
    assert len(ds.depth) == 30
    # 30 Hz, stamped with the render time on the 2 ms physics grid
    nominal = np.arange(30) * (1e9 / 30)
    assert np.all((ds.depth.t_ns - nominal >= 0) & (ds.depth.t_ns - nominal < 2e6))
    assert set(ds.depth.t_ns % 2_000_000) == {0}
    mm = cv2.imread(str(ds.depth.paths[-1]), cv2.IMREAD_UNCHANGED)
    assert mm.dtype == np.uint16 and mm.shape == (480, 640)
    valid = mm > 0
    assert valid.mean() > 0.5
    assert np.median(mm[valid]) == pytest.approx(2500, abs=30)  # the floor, 2.5 m below
    # the vehicle (on the floor for the first 0.5 s, right under the Kinect) is nearer
    assert mm[200:280, 280:360][valid[200:280, 280:360]].min() < 2480
    doc = yaml.safe_load(ds.depth.yaml_path.read_text())
    T_WS = np.array(doc["T_WS"]["data"]).reshape(4, 4)
    assert np.allclose(T_WS[:3, 3], [0.0, 0.0, 2.5])
    assert doc["intrinsics"][0] == pytest.approx(575.8) and doc["depth_scale_m"] == 0.001
