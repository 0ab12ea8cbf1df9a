"""Kinect benchmark: ms per frame for the noise model, rendering and the tracker.

``bench_kinect(n)`` returns a dict of figures; ``python benchmarks/bench_kinect.py [N]`` prints
it as JSON. ``depth_frame_ms`` is the sensor's whole frame (``KinectRig.render``: render plus
noise, from the raw depth buffer); ``render_ms`` and ``noise_ms`` time the parts separately
(the noise-free render in metres, then ``apply_kinect_noise`` on it). It measures and asserts
nothing (docs/design.md, budgets: depth frame <= 10 ms, tracker <= 3 ms). Rendering uses
``nanoflie.models.build_world`` with a ceiling Kinect when available, otherwise a small scene of
its own.
"""

from __future__ import annotations

import json
import os
import sys
import time
from typing import Any

import numpy as np

import nanoflie  # noqa: F401  (selects the EGL backend before mujoco loads)
from nanoflie.core.geometry.kinect_intrinsics import KINECT_V1
from nanoflie.estimation.kinect.background import BackgroundModel
from nanoflie.estimation.kinect.detector import Detector
from nanoflie.estimation.kinect.options import (
    BackgroundOptions,
    DetectorOptions,
    KinectTrackerOptions,
)
from nanoflie.estimation.kinect.tracker import KinectTracker
from nanoflie.sim.sensors.kinect import KinectRig, add_kinect
from nanoflie.sim.sensors.kinect_noise import apply_kinect_noise
from nanoflie.sim.sensors.options import KinectRigOptions


def _stats(ms: list[float]) -> dict[str, float]:
    a = np.asarray(ms)
    return {"p50": float(np.median(a)), "p95": float(np.percentile(a, 95)), "max": float(a.max()),
            "mean": float(a.mean())}


def _time(fn: Any, n: int) -> dict[str, float]:
    fn()
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        out.append(1e3 * (time.perf_counter() - t0))
    return _stats(out)


def _world() -> tuple[Any, str]:
    from dm_control import mjcf

    try:
        from nanoflie.models.world import build_world

        root = build_world()
        source = "nanoflie.models.build_world"
    except Exception as exc:  # the world is written concurrently; fall back to a test scene
        root = mjcf.RootElement()
        root.worldbody.add("geom", type="plane", size=[4, 4, 0.1])
        root.worldbody.add("geom", type="box", size=[0.2, 0.3, 0.4], pos=[0.5, 0.3, 0.4])
        source = f"own scene ({type(exc).__name__}: {exc})"
    root.visual.quality.shadowsize = 0
    add_kinect(root, "ceiling")
    return root, source


def bench_kinect(n: int = 100) -> dict[str, Any]:
    import mujoco

    rng = np.random.default_rng(0)
    out: dict[str, Any] = {"frames": n, "resolution": [KINECT_V1.width, KINECT_V1.height]}
    root, source = _world()
    model = mujoco.MjModel.from_xml_string(root.to_xml_string(), root.get_assets())
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    rig = KinectRig(model, "kinect", KinectRigOptions(), rng)
    out["world"] = source
    out["budget_ms"] = 10.0
    # the sensor: a noisy depth frame as the simulator makes it (render and noise together),
    # then its parts: the noise-free render (linear metres) and the noise model on it
    out["depth_frame_ms"] = _time(lambda: rig.render(data), n)
    out["render_ms"] = _time(lambda: rig.render_true(data), max(5, n // 2))
    truth = rig.render_true(data)
    out["noise_ms"] = _time(lambda: apply_kinect_noise(truth, rng), n)
    out["geoms_drawn"] = int(rig._view.scene.ngeom - rig._view.culled_last)
    out["geoms_culled"] = int(rig._view.culled_last)

    bg = np.where(np.isfinite(truth), truth, np.nan).astype(np.float32)
    model_bg = BackgroundModel(BackgroundOptions(n_frames=10))
    for _ in range(10):
        model_bg.add(apply_kinect_noise(bg, rng))
    B = model_bg.background
    scene = truth.copy()
    vv, uu = np.mgrid[0 : KINECT_V1.height, 0 : KINECT_V1.width]
    scene[(uu - 300) ** 2 + (vv - 200) ** 2 <= 14**2] = 1.5  # a 4 cm blob 1.5 m away
    frames = [apply_kinect_noise(scene, rng) for _ in range(8)]
    for s in (1, 2):
        det = Detector(DetectorOptions(downsample=s))
        it = iter(range(10**9))
        out[f"tracker_ms_downsample{s}"] = _time(
            lambda det=det, it=it: det.detect(frames[next(it) % len(frames)], B), n)
    # the whole tracker as a flight runs it: detection, tracking filter and poses (mode "both")
    from nanoflie.core.messages import DepthFrame

    tr = KinectTracker(KinectTrackerOptions(mode="both", background=BackgroundOptions(n_frames=10)))
    for i in range(10):
        tr.feed(DepthFrame(i / 30, i / 30 + 0.02, apply_kinect_noise(bg, rng)))
    seq = iter(range(10, 10**9))

    def feed() -> None:
        i = next(seq)
        tr.feed(DepthFrame(i / 30, i / 30 + 0.02, frames[i % len(frames)]))

    out["tracker_feed_ms"] = _time(feed, n)
    out["tracker_budget_ms"] = 3.0
    rig.close()
    out["load_avg_1min_after"] = round(os.getloadavg()[0], 2)
    return out


if __name__ == "__main__":
    print(json.dumps(bench_kinect(int(sys.argv[1]) if len(sys.argv) > 1 else 100), indent=2))
