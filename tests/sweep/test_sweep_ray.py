"""nanoflie sweep on a 2-CPU local Ray cluster gives the local pool's numbers."""

import json

import pytest

from nanoflie.sweep.runner import load_sweep, run_sweep

pytestmark = pytest.mark.system

ray = pytest.importorskip("ray", reason="the ray extra is not installed (pip install '.[ray]')")

TINY = """\
name: tiny_ray
scenario: hover_mocap
overrides:
  - "mission.takeoff.settle_s=1.0"
  - "mission.segments=[{goal: [0.0, 0.0, 1.0], duration_s: 2.0, record: hover}]"
axes:
  pose_source.mocap.lag_s: [0.003, 0.1]
seeds: [0, 1]
"""


@pytest.mark.slow
def test_ray_backend_equals_local(tmp_path):
    path = tmp_path / "tiny.yaml"
    path.write_text(TINY)
    spec = load_sweep(path)
    local = run_sweep(spec, tmp_path / "local", workers=1)
    on_ray = run_sweep(spec, tmp_path / "ray", workers=2, ray_address="local")
    assert not ray.is_initialized()  # the sweep shut down the cluster it started
    assert local.failed == on_ray.failed == 0
    cells = {}
    for name in ("local", "ray"):
        cells[name] = {
            p.stem: json.loads(p.read_text())["metrics"]
            for p in (tmp_path / name / "cells").glob("*.json")
        }
    assert len(cells["local"]) == 4 and cells["local"] == cells["ray"]
    assert local.rows == on_ray.rows
