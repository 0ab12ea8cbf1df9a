"""CLI contract: exit codes, messages, outputs and determinism."""

import importlib
import json
import subprocess
import sys

import pytest

from nanoflie.commands.cli import main

pytestmark = pytest.mark.system


def run_cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "nanoflie.commands.cli", *args],
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_help_exits_zero():
    r = run_cli("--help")
    assert r.returncode == 0 and "fly" in r.stdout
    for cmd in ("fly", "bench", "sweep", "regress", "serve", "record", "slam", "report"):
        assert run_cli(cmd, "--help").returncode == 0


def test_unknown_scenario_exits_2_naming_it(capsys):
    assert main(["fly", "no_such_scenario", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "no_such_scenario" in err and "hover_mocap" in err


def test_malformed_scenario_file_names_file_and_key(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        "name: bad\nvehicle: {firmware: cf9}\nmission: {segments: [{goal: [0, 0, 1]}]}\n"
    )
    assert main(["fly", str(bad), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "bad.yaml" in err and "vehicle.firmware" in err and "cf1_2014" in err
    broken = tmp_path / "broken.yaml"
    broken.write_text("name: [unclosed\n")
    assert main(["fly", str(broken), "--quiet"]) == 2
    assert "broken.yaml" in capsys.readouterr().err


def test_bad_override_and_bad_duration_exit_2(capsys):
    assert main(["fly", "hover_mocap", "--set", "vehicle.wings=2", "--quiet"]) == 2
    assert "vehicle.wings" in capsys.readouterr().err
    assert main(["fly", "hover_mocap", "--duration", "-1", "--quiet"]) == 2
    assert run_cli("fly").returncode == 2  # argparse: missing scenario


def test_fly_writes_outputs_and_is_deterministic(tmp_path):
    outs = []
    for name in ("a", "b"):
        out = tmp_path / name
        assert (
            main(
                [
                    "fly",
                    "hover_mocap",
                    "--duration",
                    "14",
                    "--out",
                    str(out),
                    "--quiet",
                    "--no-figures",
                ]
            )
            == 0
        )
        m = json.loads((out / "metrics.json").read_text())
        m.pop("realtime_factor")
        outs.append(m)
        gt = (out / "ground_truth.tum").read_text().splitlines()
        assert len(gt) > 1000 and len(gt[0].split()) == 8
        assert (out / "estimate.tum").exists()
    assert outs[0] == outs[1]
    assert outs[0]["stable"] and outs[0]["hover"]["rmse_cm"]["xyz"] > 0
    out = tmp_path / "c"
    assert (
        main(
            [
                "fly",
                "hover_mocap",
                "--duration",
                "14",
                "--seed",
                "1",
                "--out",
                str(out),
                "--quiet",
                "--no-figures",
            ]
        )
        == 0
    )
    other = json.loads((out / "metrics.json").read_text())
    assert other["hover"]["rmse_cm"] != outs[0]["hover"]["rmse_cm"]


@pytest.mark.parametrize(
    "cmd", sorted(importlib.import_module("nanoflie.commands.cli").COMMAND_MODULES)
)
def test_every_subcommand_answers_help(cmd, capsys):
    """Each subcommand module loads and documents itself (or says it is not available)."""
    with pytest.raises(SystemExit) as exc:
        main([cmd, "--help"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip()


def test_fly_writes_the_resolved_scenario(tmp_path):
    """``scenario.yaml`` in the run folder reloads to the scenario that flew, overrides included."""
    from nanoflie.scenario import load_scenario

    out = tmp_path / "run"
    args = ["fly", "hover_mocap", "--duration", "1.5", "--quiet", "--no-figures", "--out", str(out)]
    assert main([*args, "--set", "controller.thesis_pid.kp_xy_deg_m=21"]) == 0
    flown = load_scenario(str(out / "scenario.yaml"))
    assert flown == load_scenario("hover_mocap", ["controller.thesis_pid.kp_xy_deg_m=21"])
