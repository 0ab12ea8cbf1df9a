"""nanoflie sweep: a tiny grid on the local pool, the reduced table, resume and bad input."""

import csv
import json
import statistics
from dataclasses import replace

import pytest

from nanoflie.commands.cli import main
from nanoflie.sweep.runner import build_cells, load_sweep, run_sweep

pytestmark = pytest.mark.system

TINY = """\
name: tiny
scenario: hover_mocap
overrides:
  - "mission.takeoff.settle_s=1.0"
  - "mission.segments=[{goal: [0.0, 0.0, 1.0], duration_s: 2.0, record: hover}]"
axes:
  pose_source.mocap.lag_s: [0.003, 0.1]
seeds: [0, 1]
unstable_rmse_cm: 40
"""


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    d = tmp_path_factory.mktemp("sweep")
    path = d / "tiny.yaml"
    path.write_text(TINY)
    spec = load_sweep(path)
    pool = run_sweep(spec, d / "pool", workers=2)
    return d, spec, pool


def _cells(out):
    return {p.stem: json.loads(p.read_text()) for p in (out / "cells").glob("*.json")}


def test_pool_runs_every_cell_and_reduces_them(tiny):
    d, spec, res = tiny
    assert res.failed == 0 and res.resumed == 0
    cells = _cells(d / "pool")
    assert len(cells) == 4 and len({c["key"] for c in cells.values()}) == 4
    assert {(c["point"]["pose_source.mocap.lag_s"], c["seed"]) for c in cells.values()} == {
        (0.003, 0),
        (0.003, 1),
        (0.1, 0),
        (0.1, 1),
    }
    assert len(res.rows) == 2
    for row in res.rows:
        lag = row["point"]["pose_source.mocap.lag_s"]
        group = [
            c["metrics"] for c in cells.values() if c["point"]["pose_source.mocap.lag_s"] == lag
        ]
        xyz = [m["hover"]["rmse_cm"]["xyz"] for m in group]
        assert row["n"] == 2
        assert row["rmse_cm"]["xyz"]["mean"] == pytest.approx(statistics.mean(xyz), abs=1e-3)
        assert row["rmse_cm"]["xyz"]["std"] == pytest.approx(statistics.stdev(xyz), abs=1e-3)
        stable = [m["stable"] and m["hover"]["rmse_cm"]["xyz"] < 40 for m in group]
        assert row["stable_fraction"] == pytest.approx(sum(stable) / 2)
    with open(d / "pool" / "summary.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [float(r["pose_source.mocap.lag_s"]) for r in rows] == [0.003, 0.1]
    assert "| lag_s |" in (d / "pool" / "summary.md").read_text()
    summary = json.loads((d / "pool" / "summary.json").read_text())
    assert summary["axes"] == ["pose_source.mocap.lag_s"] and len(summary["cells"]) == 4


def test_in_process_equals_pool(tiny):
    d, spec, _ = tiny
    run_sweep(replace(spec, seeds=(1,)), d / "serial", workers=1)  # half the cells, to save time
    pool, serial = _cells(d / "pool"), _cells(d / "serial")
    assert len(serial) == 2 and set(serial) <= set(pool)
    assert all(pool[k]["metrics"] == serial[k]["metrics"] for k in serial)


def test_resume_skips_finished_cells(tiny, capsys):
    d, spec, _ = tiny
    out = d / "pool"
    before = {p.name: p.stat().st_mtime_ns for p in (out / "cells").glob("*.json")}
    assert main(["sweep", str(d / "tiny.yaml"), "--out", str(out), "--jobs", "1"]) == 0
    assert "4 already done, 0 to fly" in capsys.readouterr().out
    assert {p.name: p.stat().st_mtime_ns for p in (out / "cells").glob("*.json")} == before
    victim = sorted(before)[0]
    old = json.loads((out / "cells" / victim).read_text())
    (out / "cells" / victim).unlink()
    res = run_sweep(spec, out, workers=1)
    assert res.resumed == 3 and res.failed == 0
    assert json.loads((out / "cells" / victim).read_text())["metrics"] == old["metrics"]


def test_bad_sweep_file_names_the_key(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text(TINY.replace("pose_source.mocap.lag_s", "pose_source.mocap.lagg_s"))
    assert main(["sweep", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "lagg_s" in err and "lag_s" in err
    assert main(["sweep", "no_such_sweep"]) == 2
    assert "sweep_lag.yaml" in capsys.readouterr().err


def test_bundled_lag_sweep_spans_table_7_5():
    spec = load_sweep("sweep_lag")
    lags = spec.axes["pose_source.mocap.lag_s"]
    assert 0.075 in lags and 0.1 in lags and 0.003 in lags
    cells = build_cells(spec)
    assert len(cells) == len(lags) * 2 * 2 * len(spec.seeds)
    assert len({c.key for c in cells}) == len(cells)
    lag100 = next(c for c in cells if dict(c.point)["pose_source.mocap.lag_s"] == 0.1)
    assert lag100.scenario.pose_source.mocap.lag_s == 0.1
