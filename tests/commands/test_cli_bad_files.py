"""Argument checks of ``sweep``, ``regress``, ``snapshot`` and ``export-model`` (issue
"Hardening", item 6: every CLI argument is validated before work starts): each bad argument
exits 2, names it, and nothing is flown, rendered or written."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from nanoflie.commands.cli import main
from nanoflie.core.errors import ScenarioError
from nanoflie.sweep.runner import load_sweep

pytestmark = pytest.mark.system

SWEEP = "scenario: hover_mocap\naxes: {pose_source.mocap.lag_s: [0.0]}\nseeds: [0]\nduration_s: 1\n"


def _write(t: Path, name: str, text: str | bytes) -> str:
    path = t / name
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text)
    return str(path)


def _sweep(t: Path, extra: str = "", name: str = "s.yaml") -> str:
    return _write(t, name, SWEEP + extra)


def _file(t: Path) -> str:
    return _write(t, "a_file", "x")


def _dir(t: Path, name: str) -> str:
    (t / name).mkdir()
    return str(t / name)


def _baselines(t: Path, data) -> str:
    return _write(t, "b.json", json.dumps(data))


BOMB = 'a: &a ["lol","lol","lol"]\nb: &b [*a,*a,*a,*a,*a,*a,*a,*a,*a]\n'

# (id, argv builder, strings the message must hold)
CASES = [
    ("sweep-jobs", lambda t: ["sweep", _sweep(t), "--jobs", "0"], ["--jobs"]),
    ("sweep-out-file", lambda t: ["sweep", _sweep(t), "--out", _file(t)], ["--out", "a_file"]),
    ("sweep-out-proc", lambda t: ["sweep", _sweep(t), "--out", "/proc/nanoflie"], ["--out"]),
    ("sweep-binary", lambda t: ["sweep", _write(t, "b.yaml", bytes(range(256)))], ["b.yaml"]),
    ("sweep-alias", lambda t: ["sweep", _write(t, "bomb.yaml", BOMB + SWEEP)], ["alias"]),
    (
        "sweep-seed",
        lambda t: ["sweep", _write(t, "n.yaml", SWEEP.replace("[0]", "[-1]"))],
        ["key 'seeds'"],
    ),
    ("sweep-name", lambda t: ["sweep", _sweep(t, "name: ../../evil\n")], ["key 'name'"]),
    ("regress-jobs", lambda t: ["regress", "--jobs", "0"], ["--jobs"]),
    ("regress-suite", lambda t: ["regress", "--suite", "nope"], ["--suite"]),
    ("regress-set", lambda t: ["regress", "--suite", "smoke", "--set", "nope.x=1"], ["nope"]),
    (
        "regress-baselines-dir",
        lambda t: ["regress", "--suite", "smoke", "--baselines", _dir(t, "bdir")],
        ["bdir", "directory"],
    ),
    (
        "regress-baselines-binary",
        lambda t: ["regress", "--baselines", _write(t, "b.json", bytes(range(256)))],
        ["b.json", "UTF-8"],
    ),
    (
        "regress-baselines-deep",
        lambda t: ["regress", "--baselines", _write(t, "b.json", "[" * 100_000)],
        ["b.json"],
    ),
    (
        "regress-tolerance",
        lambda t: ["regress", "--baselines", _baselines(t, {"tolerances": {"x": {"abs": "a"}}})],
        ["b.json", "key 'x'"],
    ),
    (
        "regress-suite-shape",
        lambda t: [
            "regress",
            "--suite",
            "smoke",
            "--baselines",
            _baselines(
                t,
                {"suites": {"smoke": {"hover_mocap_smoke": {"metrics": {"hover.rmse_cm.x": "a"}}}}},
            ),
        ],
        ["b.json", "hover.rmse_cm.x"],
    ),
    (
        "regress-update-unwritable",
        lambda t: ["regress", "--suite", "smoke", "--update", "--baselines", "/proc/n/b.json"],
        ["--baselines"],
    ),
    (
        "snapshot-seed",
        lambda t: ["snapshot", "hover_mocap", "--out", str(t / "o"), "--seed", "-1"],
        ["--seed"],
    ),
    (
        "snapshot-yaw-rate",
        lambda t: ["snapshot", "hover_mocap", "--out", str(t / "o"), "--yaw-rate", "nan"],
        ["--yaw-rate"],
    ),
    (
        "snapshot-scale",
        lambda t: ["snapshot", "hover_mocap", "--out", str(t / "o"), "--scale", "inf"],
        ["--scale"],
    ),
    (
        "snapshot-out-file",
        lambda t: ["snapshot", "hover_mocap", "--out", _file(t) + "/x"],
        ["--out", "a_file"],
    ),
    (
        "snapshot-corruption",
        lambda t: ["snapshot", "hover_mocap", "--out", str(t / "o"), "--corruption", "nope"],
        ["--corruption"],
    ),
    (
        "export-lag-inf",
        lambda t: ["export-model", "crazyflie21", "--out", str(t / "o"), "--motor-lag-s", "inf"],
        ["--motor-lag-s"],
    ),
    (
        "export-lag-negative",
        lambda t: ["export-model", "crazyflie21", "--out", str(t / "o"), "--motor-lag-s", "-1"],
        ["--motor-lag-s"],
    ),
    (
        "export-out-inside-file",
        lambda t: ["export-model", "crazyflie21", "--out", _file(t) + "/x"],
        ["--out", "a_file"],
    ),
    ("export-name", lambda t: ["export-model", "nope", "--out", str(t / "o")], ["NAME", "nope"]),
    (
        "export-vehicle",
        lambda t: ["export-model", "crazyflie21", "--out", str(t / "o"), "--vehicle", "nope"],
        ["--vehicle"],
    ),
]


@pytest.mark.parametrize("argv, expect", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_argument_exits_2_naming_it(argv, expect, tmp_path, capsys, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)  # a default output folder would land here
    args = argv(tmp_path)
    before = sorted(p.name for p in tmp_path.iterdir())
    t0 = time.perf_counter()
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err) < 2048
    for text in expect:
        assert text in err, (text, err)
    assert time.perf_counter() - t0 < 5.0  # refused before any flight or render
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing written


def test_sweep_file_is_read_with_the_safe_reader(tmp_path) -> None:
    """The billion-laughs file is refused before expansion, and a directory is named."""
    lines = ['a0: &a0 ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    lines += [f"a{i}: &a{i} [{','.join([f'*a{i - 1}'] * 9)}]" for i in range(1, 9)]
    bomb = tmp_path / "bomb.yaml"
    bomb.write_text("\n".join(lines) + "\n" + SWEEP)
    t0 = time.perf_counter()
    with pytest.raises(ScenarioError, match="alias") as info:
        load_sweep(bomb)
    assert time.perf_counter() - t0 < 1.0 and len(str(info.value)) < 1024
    assert info.value.file == str(bomb)
    nul = tmp_path / "nul.yaml"
    nul.write_bytes(SWEEP.encode() + b"\x00")
    with pytest.raises(ScenarioError, match="nul.yaml"):
        load_sweep(nul)
    good = tmp_path / "good.yaml"
    good.write_text(SWEEP)
    spec = load_sweep(good)
    assert spec.name == "good" and spec.seeds == (0,)
