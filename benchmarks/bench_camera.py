"""Benchmark: the PAL fisheye camera, ms per 720x576 interlaced frame with all artefacts.

Two fields are rendered (the vehicle moving between them), remapped, woven and put through the
whole PAL chain: noise, border, motor interference (unregulated supply, 90 % thrust) and
transmission corruption (20 %). The scene is ``build_world("crazyflie1_camera", "mocap_lab")``
with the camera ``cf/pal`` when nanoflie.models provides it, else a textured room of its own.
It measures; it asserts nothing. ``python benchmarks/bench_camera.py`` prints JSON.
"""

from __future__ import annotations

import nanoflie  # noqa: F401  (sets MUJOCO_GL=egl before mujoco is imported)

# isort: split

import dataclasses
import json
import os
import time

import cv2
import mujoco
import numpy as np

from nanoflie.sim.sensors.options import CorruptionOptions, InterferenceOptions, PalCameraOptions
from nanoflie.sim.sensors.pal import PalCamera

FALLBACK_SCENE = """
<mujoco>
  <visual><quality shadowsize="0"/></visual>
  <asset>
    <texture name="floor" type="2d" builtin="checker" width="512" height="512" rgb1=".8 .8 .8"
             rgb2=".2 .2 .2" mark="random" random="0.05" markrgb="1 1 1"/>
    <texture name="wall" type="2d" builtin="flat" width="512" height="512" rgb1=".5 .45 .4"
             mark="random" random="0.2" markrgb="1 1 1"/>
    <material name="floor" texture="floor" texrepeat="10 10"/>
    <material name="wall" texture="wall" texrepeat="4 2"/>
  </asset>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" castshadow="false"/>
    <geom type="plane" size="5 5 0.1" material="floor"/>
    <geom type="box" pos="4 0 1.5" size="0.05 5 1.5" material="wall"/>
    <geom type="box" pos="0 4 1.5" size="5 0.05 1.5" material="wall"/>
    <geom type="box" pos="0 -4 1.5" size="5 0.05 1.5" material="wall"/>
    <geom type="box" pos="2 1 0.4" size="0.3 0.3 0.4" rgba=".7 .2 .2 1"/>
    <geom type="cylinder" pos="2.5 -1 0.6" size="0.2 0.6" rgba=".2 .3 .7 1"/>
    <body name="cf" pos="0 0 1">
      <freejoint/>
      <geom type="box" size="0.04 0.04 0.01" rgba=".1 .1 .1 1"/>
      <camera name="pal" pos="0.02 0 -0.015" xyaxes="0 -1 0 0 0 1"/>
    </body>
  </worldbody>
</mujoco>
"""


def _scene() -> tuple[mujoco.MjModel, str, str]:
    try:
        from nanoflie.models.world import build_world

        root = build_world("crazyflie1_camera", "mocap_lab")
        model = mujoco.MjModel.from_xml_string(root.to_xml_string(), root.get_assets())
        return model, "cf/pal", "build_world(crazyflie1_camera, mocap_lab)"
    except ImportError:
        return mujoco.MjModel.from_xml_string(FALLBACK_SCENE), "pal", "fallback textured room"


def _stats(ms: list[float]) -> dict[str, float]:
    arr = np.asarray(ms)
    return {"p50": float(np.percentile(arr, 50)), "p95": float(np.percentile(arr, 95)),
            "mean": float(arr.mean()), "max": float(arr.max())}


def _frames(cam: PalCamera, model: mujoco.MjModel, data: mujoco.MjData,
            n: int) -> tuple[list[float], list[float], list[float]]:
    """Wall ms, CPU ms and chain ms of ``n`` frames after 3 warm-up frames."""
    total, cpu, chain = [], [], []
    for i in range(n + 3):
        c0, t0 = time.process_time(), time.perf_counter()
        older = cam.render_field(data, cam.options.older_parity)
        if model.nq >= 7:
            data.qpos[1] += 0.01 * (1 if i % 2 else -1)  # the vehicle moves between the fields
            mujoco.mj_forward(model, data)
        newer = cam.render_field(data, 1 - cam.options.older_parity)
        t2 = time.perf_counter()
        cam.compose(older, newer, t_capture=0.04 * i, thrust_frac=0.9, vbat_v=3.6, seq=i)
        t3, c3 = time.perf_counter(), time.process_time()
        if i >= 3:
            total.append((t3 - t0) * 1e3)
            cpu.append((c3 - c0) * 1e3)
            chain.append((t3 - t2) * 1e3)
    return total, cpu, chain


def _field_stages(cam: PalCamera, data: mujoco.MjData, n: int) -> dict[str, list[float]]:
    """Render, grey and remap ms per field: the two fields of ``n`` frames after 3 warm-ups,
    stage by stage (not part of ``frame_ms``)."""
    stages: dict[str, list[float]] = {"render": [], "grey": [], "remap": []}

    def field(parity: int, record: bool) -> np.ndarray:
        t0 = time.perf_counter()
        raw = cam._render_raw(data)
        t1 = time.perf_counter()
        if not cam.options.colour:
            raw = cv2.cvtColor(raw, cv2.COLOR_RGB2GRAY)
        t2 = time.perf_counter()
        out = cam.remap.remap_field(raw, parity, bottom_up=True)
        t3 = time.perf_counter()
        if record:
            stages["render"].append((t1 - t0) * 1e3)
            stages["grey"].append((t2 - t1) * 1e3)
            stages["remap"].append((t3 - t2) * 1e3)
        return out

    for i in range(n + 3):
        field(cam.options.older_parity, i >= 3)
        field(1 - cam.options.older_parity, i >= 3)
    return stages


def _variants(model: mujoco.MjModel, camera_name: str, data: mujoco.MjData,
              options: PalCameraOptions, n_frames: int) -> dict:
    """The same frames with ``mipmap="nearest"`` and with culling off."""
    variants = {}
    for name, variant in (("mipmap_nearest", dataclasses.replace(options, mipmap="nearest")),
                          ("no_culling", dataclasses.replace(options, cull=False))):
        with PalCamera(model, camera_name, variant, np.random.default_rng(0)) as cam:
            frame_ms, cpu_ms, _ = _frames(cam, model, data, max(10, n_frames // 2))
        variants[name] = {"frame_ms": _stats(frame_ms), "cpu_ms": _stats(cpu_ms)}
    return variants


def bench_camera(n_frames: int = 50, options: PalCameraOptions | None = None) -> dict:
    """Time ``n_frames`` interlaced frames (after 3 warm-up frames); figures in ms.

    ``frame_ms`` is the whole frame as the simulator makes it (two ``render_field`` calls and
    ``compose``). ``stages_ms`` splits it: per field the render (scene update, culling, draw and
    read-back), the grey conversion and the fisheye remap; per frame the PAL chain (``compose``:
    weave, noise, border, interference, corruption). ``cpu_ms`` is the process CPU time per frame
    (all threads, the renderer's included), which the machine's other load inflates less.
    ``variants`` times the same frames with ``mipmap="nearest"`` and with culling off.
    """
    model, camera_name, scene = _scene()
    data = mujoco.MjData(model)
    if model.nq >= 7:  # lift the free-flying vehicle off the floor
        data.qpos[2] += 1.0
    mujoco.mj_forward(model, data)
    options = options or dataclasses.replace(
        PalCameraOptions(),
        interference=InterferenceOptions(regulator=False),
        corruption=CorruptionOptions(rate=0.2),
    )
    rng = np.random.default_rng(0)
    with PalCamera(model, camera_name, options, rng) as cam:
        total, cpu, chain = _frames(cam, model, data, n_frames)
        stages = _field_stages(cam, data, n_frames)
        view = cam.view
        drawn = cam._renderer.scene.ngeom - cam._renderer.culled_last
        hidden = int(cam._renderer.hidden.sum())
        culled = cam._renderer.culled_last
    variants = _variants(model, camera_name, data, options, n_frames)
    return {
        "scene": scene,
        "frames": n_frames,
        "image": [576, 720, 3] if options.colour else [576, 720],
        "pinhole_per_field": [view.field_height, view.width],
        "pinhole_fovy_deg": round(view.fovy_deg, 2),
        "supersample": options.remap.supersample,
        "frame_ms": _stats(total),
        "cpu_ms": _stats(cpu),
        "stages_ms": {
            "render_per_field": _stats(stages["render"]),
            "grey_per_field": _stats(stages["grey"]),
            "remap_per_field": _stats(stages["remap"]),
            "chain_per_frame": _stats(chain),
        },
        "geoms": {"drawn": int(drawn), "culled": int(culled),
                  "never_visible": hidden},
        "variants": variants,
        "budget_ms": 25.0,
        "load_avg_1min_after": round(os.getloadavg()[0], 2),
    }


if __name__ == "__main__":
    print(json.dumps(bench_camera(), indent=2))
