"""``nanoflie sweep --out``: another run's folder is refused unless ``--force`` (issue
"Hardening" 8); the folder of an earlier (or killed) run of the same sweep is resumed."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from nanoflie.commands.cli import main
from nanoflie.sweep.runner import is_sweep_folder

pytestmark = pytest.mark.system

SWEEP = "scenario: hover_mocap\naxes: {pose_source.mocap.lag_s: [0.0]}\nseeds: [0]\nduration_s: 1\n"


def _spec(tmp_path: Path, name: str = "s") -> str:
    path = tmp_path / f"{name}.yaml"
    path.write_text(SWEEP)
    return str(path)


def _summary(folder: Path, name: str) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "summary.json").write_text(json.dumps({"sweep": {"name": name}, "rows": []}))


def test_another_runs_folder_is_refused_then_forced(tmp_path, capsys) -> None:
    out = tmp_path / "o"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    argv = ["sweep", _spec(tmp_path), "--out", str(out), "--jobs", "1", "--quiet"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "--force" in err and "--out" in err and "Traceback" not in err
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]  # nothing flown or written
    assert main([*argv, "--force"]) == 0
    assert (out / "notes.txt").read_text() == "mine" and (out / "summary.json").is_file()
    assert len(list((out / "cells").glob("*.json"))) == 1


def test_a_summary_of_another_sweep_is_refused(tmp_path, capsys) -> None:
    out = tmp_path / "o"
    _summary(out, "other")
    assert main(["sweep", _spec(tmp_path), "--out", str(out), "--quiet"]) == 2
    assert "another run" in capsys.readouterr().err
    assert not (out / "cells").exists()


def test_the_same_sweeps_folder_resumes(tmp_path, capsys) -> None:
    out = tmp_path / "o"
    argv = ["sweep", _spec(tmp_path), "--out", str(out), "--jobs", "1"]
    assert main(argv) == 0
    capsys.readouterr()
    assert main(argv) == 0
    assert "1 already done, 0 to fly" in capsys.readouterr().out


def test_what_counts_as_the_same_sweeps_folder(tmp_path) -> None:
    killed = tmp_path / "killed"
    (killed / "cells").mkdir(parents=True)  # a sweep killed before its first cell finished
    (killed / "summary.json.tmp").write_text("{")  # ... or inside write_json
    assert is_sweep_folder(killed, "s")
    _summary(tmp_path / "same", "s")
    assert is_sweep_folder(tmp_path / "same", "s")
    assert not is_sweep_folder(tmp_path / "same", "t")
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "summary.json").write_text("not json")
    assert not is_sweep_folder(broken, "s")
    stray = tmp_path / "stray"
    (stray / "cells").mkdir(parents=True)
    (stray / "metrics.json").write_text("{}")  # a fly run's output beside
    assert not is_sweep_folder(stray, "s")
