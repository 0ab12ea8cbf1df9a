"""Hostile or unlucky input (issue "Hardening", items 2, 6, 7 and 8): each gets exit 2 naming
the file, key or argument, quickly and before any work; ``--out`` never overwrites another run
without ``--force``."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import pytest

from nanoflie.commands.cli import main
from nanoflie.core.config import short_repr, staged_dir
from nanoflie.core.errors import ScenarioError
from nanoflie.scenario import load_scenario

pytestmark = pytest.mark.system

MISSION = "mission: {segments: [{goal: [0, 0, 1], duration_s: 1}]}\n"
SHORT = ["--duration", "0.5", "--quiet", "--no-figures"]


def billion_laughs(levels: int = 9) -> str:
    """The classic YAML bomb under ``description:`` (9**levels strings once expanded)."""
    lines = ["name: bomb", "description:", '  a0: &a0 ["lol","lol","lol","lol","lol","lol","lol"]']
    for i in range(1, levels):
        lines.append(f"  a{i}: &a{i} [{','.join([f'*a{i - 1}'] * 9)}]")
    return "\n".join(lines) + "\n" + MISSION


def test_yaml_bomb_exits_2_quickly_and_briefly(tmp_path, capsys) -> None:
    bomb = tmp_path / "bomb.yaml"
    bomb.write_text(billion_laughs())
    assert len(bomb.read_bytes()) < 1000
    t0 = time.perf_counter()
    assert main(["fly", str(bomb), "--quiet"]) == 2
    assert time.perf_counter() - t0 < 2.0
    err = capsys.readouterr().err
    assert "bomb.yaml" in err and "alias" in err and len(err) < 1024


def test_short_repr_is_bounded_for_a_shared_structure() -> None:
    leaf: list = ["lol"] * 9
    for _ in range(12):  # 9**12 strings if written out
        leaf = [leaf] * 9
    t0 = time.perf_counter()
    text = short_repr(leaf)
    # Written out it is 9**12 strings (hours); bounded, microseconds: 2 s leaves room for load.
    assert len(text) <= 120 and time.perf_counter() - t0 < 2.0
    assert len(short_repr("x" * 10_000)) <= 120


def test_error_messages_quote_huge_values_briefly(tmp_path) -> None:
    path = tmp_path / "huge.yaml"
    path.write_text(f"name: huge\ndescription: [{', '.join(['1'] * 50_000)}]\n" + MISSION)
    with pytest.raises(ScenarioError) as info:
        load_scenario(str(path))
    assert info.value.key == "description" and len(str(info.value)) < 400
    big = tmp_path / "bigint.yaml"
    big.write_text("name: big\nseed: " + "9" * 400 + "\n" + MISSION)
    with pytest.raises(ScenarioError) as info:
        load_scenario(str(big))
    assert info.value.key == "seed" and len(str(info.value)) < 400


def _scenario(tmp_path: Path, name: str, text: str) -> str:
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def _nan_dataset(tmp_path: Path) -> str:
    imu = tmp_path / "ds" / "mav0" / "imu0"
    imu.mkdir(parents=True)
    rows = [f"{k * 5_000_000},0,0,0,0,0,9.81" for k in range(1, 5)]
    rows[2] = "15000000,nan,0,0,0,0,9.81"
    (imu / "data.csv").write_text("#timestamp,wx,wy,wz,ax,ay,az\n" + "\n".join(rows) + "\n")
    return str(tmp_path / "ds")


def _malformed_summary(tmp_path: Path) -> str:
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    summary = {"axes": ["pose_source.mocap.lag_s"], "rows": [{"n": 2, "point": {}}]}
    (sweep / "summary.json").write_text(json.dumps(summary))
    return str(sweep)


# (id, argv builder, strings the message must hold)
CASES = [
    ("seed", lambda t: ["fly", "hover_mocap", "--seed", "-1", "--quiet"], ["--seed"]),
    ("duration-nan", lambda t: ["fly", "hover_mocap", "--duration", "nan"], ["--duration"]),
    ("duration-inf", lambda t: ["fly", "hover_mocap", "--duration", "inf"], ["--duration"]),
    (
        "not-utf8",
        lambda t: ["fly", _latin1(t)],
        ["latin.yaml", "UTF-8"],
    ),
    ("directory", lambda t: ["fly", str((t / "x.yaml").mkdir() or t / "x.yaml")], ["x.yaml"]),
    ("out-is-a-file", lambda t: ["fly", "hover_mocap", "--out", _file(t)], ["--out", "a_file"]),
    (
        "out-inside-a-file",
        lambda t: ["fly", "hover_mocap", "--out", _file(t) + "/run"],
        ["--out", "a_file"],
    ),
    ("out-unwritable", lambda t: ["fly", "hover_mocap", "--out", "/proc/nanoflie"], ["--out"]),
    ("serve-port", lambda t: ["serve", "hover_mocap", "--port", "70000"], ["--port", "65035"]),
    ("serve-side-ports", lambda t: ["serve", "hover_mocap", "--port", "65500"], ["--port"]),
    ("report-summary", lambda t: ["report", _malformed_summary(t)], ["summary.json", "rows[0]"]),
    ("slam-nan-imu", lambda t: ["slam", _nan_dataset(t), "--out", str(t / "o")], ["imu0", "NaN"]),
    (
        "slam-binary-camera",
        lambda t: ["slam", str(t), "--camera", _binary(t), "--out", str(t / "o")],
        ["cam.yaml"],
    ),
    (
        "outages-reversed",
        lambda t: ["fly", _scenario(t, "o.yaml", "name: o\n" + OUTAGE + MISSION)],
        ["pose_source.mocap.outages_s[0]"],
    ),
    (
        "goal-far-away",
        lambda t: ["fly", "hover_mocap", "--set", "mission.segments=[{goal: [1000000.0, 0, 1]}]"],
        ["mission.segments[0].goal", "outside"],
    ),
    (
        "name-escapes-runs",
        lambda t: ["fly", _scenario(t, "e.yaml", "name: ../../evil\n" + MISSION)],
        ["key 'name'"],
    ),
    (
        "alias-in-set",
        lambda t: ["fly", "hover_mocap", "--set", "description=*a"],
        ["description", "alias"],
    ),
]
OUTAGE = "pose_source: {mocap: {outages_s: [[5.0, 3.0]]}}\n"


def _file(t: Path) -> str:
    (t / "a_file").write_text("x")
    return str(t / "a_file")


def _latin1(t: Path) -> str:
    (t / "latin.yaml").write_bytes("name: caf\xe9\n".encode("latin-1") + MISSION.encode())
    return str(t / "latin.yaml")


def _binary(t: Path) -> str:
    (t / "cam.yaml").write_bytes(bytes(range(256)) * 4)
    return str(t / "cam.yaml")


@pytest.mark.parametrize("argv, expect", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_exits_2_naming_it(argv, expect, tmp_path, capsys, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)  # a default output folder would land here
    args = argv(tmp_path)
    t0 = time.perf_counter()
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    for text in expect:
        assert text in err, (text, err)
    assert time.perf_counter() - t0 < 5.0  # refused before any flight
    assert not (tmp_path / "runs").exists() and not (tmp_path / "o").exists()


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into a read-only folder")
def test_read_only_out_refused_before_the_flight(tmp_path, capsys) -> None:
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        assert main(["fly", "hover_mocap", "--out", str(ro), *SHORT]) == 2
    finally:
        ro.chmod(0o755)
    assert "not writable" in capsys.readouterr().err


def test_out_of_another_run_needs_force(tmp_path, capsys) -> None:
    out = tmp_path / "run"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    assert main(["fly", "hover_mocap", "--out", str(out), *SHORT]) == 2
    assert "--force" in capsys.readouterr().err and not (out / "metrics.json").exists()
    assert main(["fly", "hover_mocap", "--out", str(out), "--force", *SHORT]) == 0
    assert (out / "notes.txt").read_text() == "mine" and (out / "metrics.json").is_file()
    # the same scenario and seed again: an earlier run of this flight, overwritten
    assert main(["fly", "hover_mocap", "--out", str(out), *SHORT]) == 0
    # another seed is another run
    assert main(["fly", "hover_mocap", "--out", str(out), "--seed", "3", *SHORT]) == 2
    assert json.loads((out / "metrics.json").read_text())["seed"] == 0
    assert [p.name for p in tmp_path.iterdir()] == ["run"]  # no staging folder left


def test_default_out_twice_in_a_row(tmp_path, monkeypatch) -> None:
    """``make fly`` twice: the default runs/<scenario>-<seed>/ of the same flight is rewritten."""
    monkeypatch.chdir(tmp_path)
    for _ in range(2):
        assert main(["fly", "hover_mocap", *SHORT]) == 0
    assert (tmp_path / "runs/hover_mocap-0/metrics.json").is_file()
    assert [p.name for p in (tmp_path / "runs").iterdir()] == ["hover_mocap-0"]


def test_staged_dir_leaves_the_old_run_on_failure(tmp_path) -> None:
    out = tmp_path / "run"
    with staged_dir(out) as tmp:
        (tmp / "metrics.json").write_text("old")
    with pytest.raises(RuntimeError), staged_dir(out) as tmp:
        (tmp / "metrics.json").write_text("half")
        raise RuntimeError("killed mid-write")
    assert (out / "metrics.json").read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["run"]
