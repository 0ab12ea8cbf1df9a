"""A ``kill -9`` of ``nanoflie record`` leaves a marked, row-complete dataset whose prefix loads.

Also: a finished recording carries the completion marker, and recording again into the same
folder leaves exactly the frames it lists.
"""

from __future__ import annotations

import nanoflie  # noqa: F401  (sets MUJOCO_GL=egl before mujoco is imported)

# isort: split

import logging
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from nanoflie.analysis.dataset import RECORDING_MANIFEST, load_euroc
from nanoflie.commands.cli import main

pytestmark = pytest.mark.flight

_MAIN = "import sys; from nanoflie.commands.cli import main; sys.exit(main(sys.argv[1:]))"


def _rows(path: Path) -> int:
    try:
        return sum(1 for line in path.read_text().splitlines() if line and line[0] != "#")
    except OSError:
        return 0


def _kill_mid_record(out: Path, frames_before_kill: int = 25) -> None:
    """Start a 4 s record and SIGKILL it once ``frames_before_kill`` frames are listed."""
    proc = subprocess.Popen(
        [sys.executable, "-c", _MAIN, "record", "hover_mocap", "--out", str(out),
         "--duration", "4", "--seed", "5", "--quiet", "--no-video"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env={**os.environ, "MUJOCO_GL": "egl"},
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 90.0
        cam_csv = out / "mav0/cam0/data.csv"
        while time.monotonic() < deadline and proc.poll() is None:
            if _rows(cam_csv) >= frames_before_kill:
                break
            time.sleep(0.05)
        assert proc.poll() is None, f"record ended before the kill: {proc.stderr.read()!r}"
        assert _rows(cam_csv) >= frames_before_kill, "record listed too few frames in 90 s"
        os.kill(proc.pid, signal.SIGKILL)
        assert proc.wait(timeout=10) == -signal.SIGKILL
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
        proc.stderr.close()


def _assert_row_complete(root: Path) -> None:
    """Every csv ends with a newline and has the header's number of columns on every row."""
    csvs = sorted(root.rglob("*.csv"))
    assert {p.relative_to(root).as_posix() for p in csvs} >= {
        "cam0/data.csv", "cam0/timing.csv", "imu0/data.csv",
        "state_groundtruth_estimate0/data.csv", "attitude0/data.csv",
    }  # fmt: skip
    for p in csvs:
        text = p.read_text()
        assert text.endswith("\n"), f"{p} is cut mid-row"
        header, *rows = text.splitlines()
        assert header.startswith("#") and rows, f"{p} has no rows"
        n = header.count(",")
        bad = [i for i, r in enumerate(rows, start=2) if r.count(",") != n]
        assert not bad, f"{p}: lines {bad[:5]} do not have {n + 1} columns"


def _stamps(path: Path) -> np.ndarray:
    return np.loadtxt(path, delimiter=",", usecols=0, dtype=np.int64, ndmin=1)


def test_killed_record_leaves_a_marked_dataset_whose_prefix_loads(tmp_path, caplog) -> None:
    _kill_mid_record(tmp_path)
    root = tmp_path / "mav0"
    assert yaml.safe_load((root / RECORDING_MANIFEST).read_text())["complete"] is False
    _assert_row_complete(root)
    t_end = min(_stamps(root / "imu0/data.csv")[-1],
                _stamps(root / "state_groundtruth_estimate0/data.csv")[-1])  # fmt: skip
    listed = _stamps(root / "cam0/data.csv")
    expected = int(np.count_nonzero(listed <= t_end))
    assert expected >= 20
    with caplog.at_level(logging.WARNING, logger="nanoflie.analysis.dataset"):
        ds = load_euroc(tmp_path)
    assert f"incomplete recording, {expected} frames usable" in caplog.text
    assert ds.complete is False and len(ds.cam0) == expected and ds.cam0.missing == 0
    for series in (ds.imu, ds.groundtruth, ds.attitude, ds.baro, ds.cam0):
        assert series.t_ns[-1] <= t_end
    assert len(ds.groundtruth.traj) == len(ds.groundtruth.t_ns)
    image = cv2.imread(str(ds.cam0.paths[-1]), cv2.IMREAD_UNCHANGED)
    assert image is not None and image.shape == (576, 720)
    # recording again into the killed one: the stale frames go, what is on disk is what is listed
    assert main(["record", "hover_mocap", "--out", str(tmp_path), "--duration", "0.5",
                 "--seed", "5", "--quiet", "--no-video"]) == 0  # fmt: skip
    ds = load_euroc(tmp_path)
    on_disk = sorted(p.name for p in (root / "cam0/data").iterdir())
    assert ds.complete is True and on_disk == sorted(p.name for p in ds.cam0.paths)
    assert 10 <= len(on_disk) <= 13  # 0.5 s at 25 fps


def test_finished_record_is_marked_and_a_foreign_folder_refused(tmp_path, capsys, caplog):
    assert main(["record", "hover_mocap", "--out", str(tmp_path / "a"), "--duration", "0.5",
                 "--seed", "2", "--quiet", "--no-video"]) == 0  # fmt: skip
    doc = yaml.safe_load((tmp_path / "a/mav0" / RECORDING_MANIFEST).read_text())
    assert doc["complete"] is True and doc["rows"]["cam"] == len(load_euroc(tmp_path / "a").cam0)
    assert load_euroc(tmp_path / "a").complete is True
    (tmp_path / "a/mav0" / RECORDING_MANIFEST).unlink()  # as a published dataset: no manifest
    with caplog.at_level(logging.WARNING, logger="nanoflie.analysis.dataset"):
        assert load_euroc(tmp_path / "a").complete is None
    assert "incomplete" not in caplog.text
    foreign = tmp_path / "b/mav0"
    foreign.mkdir(parents=True)
    (foreign / "notes.txt").write_text("not a recording\n")
    assert main(["record", "hover_mocap", "--out", str(tmp_path / "b"), "--duration", "0.5",
                 "--quiet"]) == 2  # fmt: skip
    assert "did not write" in capsys.readouterr().err
    assert [p.name for p in foreign.iterdir()] == ["notes.txt"]
