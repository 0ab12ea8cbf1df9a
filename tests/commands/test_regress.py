"""nanoflie regress: tolerance semantics, and a worsened gain fails while restoring it passes."""

import json
from dataclasses import fields

import pytest

from nanoflie.commands.cli import main
from nanoflie.commands.regress import DEFAULT_TOLERANCES, SUITES, compare, entry_metrics, flatten
from nanoflie.control.options import ThesisPidOptions

pytestmark = pytest.mark.system

SPEC = {"scenario": "s", "overrides": [], "seeds": [0], "duration_s": None}


def _status(rows, metric):
    return next(r.status for r in rows if r.metric == metric)


def test_compare_applies_abs_plus_rel_tolerance_one_sided():
    tol = {"hover.rmse_cm.*": {"abs": 0.5, "rel": 0.1}}  # margin at old=10: 1.5 cm
    old = {"spec": SPEC, "metrics": {"stable": True, "hover.rmse_cm.xyz": 10.0}}
    assert (
        _status(
            compare("e", old, {"stable": True, "hover.rmse_cm.xyz": 11.4}, SPEC, tol),
            "hover.rmse_cm.xyz",
        )
        == "ok"
    )
    rows = compare("e", old, {"stable": True, "hover.rmse_cm.xyz": 11.6}, SPEC, tol)
    assert _status(rows, "hover.rmse_cm.xyz") == "REGRESSED" and any(r.failed for r in rows)
    rows = compare("e", old, {"stable": True, "hover.rmse_cm.xyz": 8.0}, SPEC, tol)
    assert _status(rows, "hover.rmse_cm.xyz") == "improved" and not any(r.failed for r in rows)
    rows = compare("e", old, {"stable": False, "hover.rmse_cm.xyz": None}, SPEC, tol)
    assert _status(rows, "stable") == "UNSTABLE" and _status(rows, "hover.rmse_cm.xyz") == "MISSING"
    assert compare("e", None, {"stable": True}, SPEC, tol)[0].status == "NO BASELINE"
    changed = dict(SPEC, seeds=[1])
    assert compare("e", old, {"stable": True, "hover.rmse_cm.xyz": 10.0}, changed, tol)[0].failed


def test_entry_metrics_average_seeds_and_stable_needs_every_seed():
    a = {"stable": True, "hover": {"rmse_cm": {"xyz": 4.0}, "n": 10}, "scenario": "s"}
    b = {"stable": False, "hover": {"rmse_cm": {"xyz": 6.0}, "n": 10}, "scenario": "s"}
    assert flatten(a) == {"hover.rmse_cm.xyz": 4.0, "hover.n": 10}
    m = entry_metrics([a, b], DEFAULT_TOLERANCES)
    assert m == {"stable": False, "hover.rmse_cm.xyz": 5.0}  # hover.n has no tolerance


def test_default_suite_covers_hover_and_waypoints():
    names = {e.name for e in SUITES["default"]}
    assert {"hover_mocap", "hover_mocap_lag75", "waypoints_mocap"} <= names


@pytest.mark.slow
def test_worsened_gain_fails_and_restoring_passes(tmp_path, capsys):
    base = tmp_path / "baselines.json"
    args = ["regress", "--suite", "smoke", "--baselines", str(base)]
    assert main([*args, "--update"]) == 0
    data = json.loads(base.read_text())
    entry = data["suites"]["smoke"]["hover_mocap_smoke"]
    assert entry["metrics"]["stable"] is True and entry["metrics"]["hover.rmse_cm.xyz"] > 0
    capsys.readouterr()

    kd = next(f.name for f in fields(ThesisPidOptions) if f.name.startswith("kd_xy"))
    weak = 0.2 * getattr(ThesisPidOptions(), kd)
    assert main([*args, "--set", f"controller.thesis_pid.{kd}={weak}"]) == 1
    assert "REGRESSED" in capsys.readouterr().out

    assert main(args) == 0
    assert "no regressions" in capsys.readouterr().out

    # a vehicle that cannot hold itself up: newly unstable, exit 1
    assert main([*args, "--set", "controller.thesis_pid.hover_thrust_pwm=30000"]) == 1
    assert "UNSTABLE" in capsys.readouterr().out
    assert json.loads(base.read_text()) == data  # only --update writes


def test_bad_suite_and_missing_baseline(tmp_path, capsys):
    assert main(["regress", "--suite", "nope"]) == 2
    assert "smoke" in capsys.readouterr().err
    bad = tmp_path / "b.json"
    bad.write_text("{not json")
    assert main(["regress", "--suite", "smoke", "--baselines", str(bad)]) == 2
    assert "b.json" in capsys.readouterr().err
