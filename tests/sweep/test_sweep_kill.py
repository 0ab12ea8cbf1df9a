"""``kill -9`` of ``nanoflie sweep``: its pool workers die with it instead of waiting forever."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from nanoflie.sweep.runner import is_sweep_folder

pytestmark = pytest.mark.system

SWEEP = """\
name: killed
scenario: hover_mocap
overrides:
  - "mission.takeoff.settle_s=1.0"
  - "mission.segments=[{goal: [0.0, 0.0, 1.0], duration_s: 20.0, record: hover}]"
axes:
  pose_source.mocap.lag_s: [0.003, 0.1]
seeds: [0, 1]
"""


def _children(pid: int) -> list[int]:
    """Every descendant of ``pid`` (psutil if installed, else /proc)."""
    try:
        import psutil
    except ModuleNotFoundError:
        return _proc_children(pid)
    try:
        return [c.pid for c in psutil.Process(pid).children(recursive=True)]
    except psutil.NoSuchProcess:
        return []


def _proc_children(pid: int) -> list[int]:
    parents: dict[int, int] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            parents[int(entry.name)] = int(stat.rsplit(")", 1)[1].split()[1])
    found, frontier = [], [pid]
    while frontier:
        p = frontier.pop()
        kids = [c for c, pp in parents.items() if pp == p]
        found += kids
        frontier += kids
    return found


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"  # a zombie has exited


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_sigkill_of_sweep_takes_its_workers_with_it(tmp_path: Path) -> None:
    spec = tmp_path / "killed.yaml"
    spec.write_text(SWEEP)
    code = "import sys; from nanoflie.commands.cli import main; sys.exit(main(sys.argv[1:]))"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-c",
            code,
            "sweep",
            str(spec),
            "--out",
            str(tmp_path / "o"),
            "--jobs",
            "2",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env={**os.environ, "MUJOCO_GL": "egl"},
    )
    family: list[int] = []
    try:
        deadline = time.monotonic() + 15.0
        workers: list[int] = []
        while time.monotonic() < deadline and proc.poll() is None:
            workers = [c for c in _children(proc.pid) if "spawn_main" in _cmdline(c)]
            if len(workers) >= 2:
                break
            time.sleep(0.1)
        assert len(workers) >= 2, "the sweep started no pool workers within 15 s"
        time.sleep(3.0)  # past their start-up: importing, then flying a cell
        family = _children(proc.pid)
        assert proc.poll() is None, "the sweep ended before it was killed"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=5)
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and any(_alive(p) for p in family):
            time.sleep(0.1)
        left = [p for p in family if _alive(p)]
        assert not left, f"processes of the killed sweep still running: {left}"
        # the rerun's --out guard takes the killed sweep's folder as its own, to resume
        assert is_sweep_folder(tmp_path / "o", "killed")
    finally:  # leave nothing behind, even when the test fails
        if proc.poll() is None:
            family += _children(proc.pid)
            proc.kill()
            proc.wait(timeout=5)
        for p in family:
            if _alive(p):
                os.kill(p, signal.SIGKILL)
