"""``kill -9`` acceptance of issue "Hardening": ``nanoflie record`` and ``nanoflie sweep``.

record: one full recording must end marked ``complete: true``. Then ``runs`` recordings are
each killed with SIGKILL at a random point of their flight: a fraction of the sim time drawn
uniformly from [0, 1) (a seeded numpy Generator), reached when the IMU file's last row is that
far in. (A point of the recording rather than of the wall clock, whose start-up and speed
vary with the machine's load.) Every one must leave a dataset marked ``complete: false`` (or
``true`` if it finished first) whose usable prefix loads with "incomplete recording, N frames
usable" and replays through ``nanoflie slam`` (exit 0 with poses, or 1: the estimator gave
none on a prefix too short; 2 only for "no cam0 frames" when N is 0; never a traceback). A
dataset without the marker is a failure.

sweep: a grid of short cells on two pool workers is killed once the first cell is saved;
every process of it must be gone within 5 s, and a rerun must fly only the cells not saved
(the saved ones untouched) and complete the table.

Run: ``python benchmarks/kill_record.py [--runs 10] [--seed 0] [--duration 6] [--only
record|sweep] [--out FILE.json]``. Each phase is bounded in time; the output is JSON.
Not part of the unit suite (tests/commands/test_record_crash.py and
tests/sweep/test_sweep_kill.py are the bounded versions).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

MAIN = "import sys; from nanoflie.commands.cli import main; sys.exit(main(sys.argv[1:]))"
ENV = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
MANIFEST = "recording.yaml"


def _nanoflie(*argv: str, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", MAIN, *argv], env=ENV, **kw)


def _record_argv(out: Path, duration: float, seed: int, scenario: str) -> list[str]:
    return ["record", scenario, "--out", str(out), "--duration", str(duration),
            "--seed", str(seed), "--quiet", "--no-video"]


def _manifest(root: Path) -> dict | None:
    try:
        doc = yaml.safe_load((root / MANIFEST).read_text())
    except (OSError, yaml.YAMLError):
        return None
    return doc if isinstance(doc, dict) else None


def _slam(dataset: Path, out: Path, timeout_s: float = 300.0) -> dict:
    """``nanoflie slam`` on ``dataset``: exit code, poses, status, ATE, the last stderr line."""
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-c", MAIN, "slam", str(dataset), "--out", str(out)],
                          env=ENV, capture_output=True, text=True, timeout=timeout_s)
    res: dict = {"rc": proc.returncode, "wall_s": round(time.monotonic() - t0, 2),
                 "traceback": "Traceback" in proc.stderr}
    lines = [ln for ln in proc.stderr.replace("\r", "\n").splitlines() if ln.strip()]
    res["stderr_tail"] = lines[-1][:300] if lines else ""
    try:
        m = json.loads((out / "metrics.json").read_text())
    except (OSError, ValueError):
        return res
    res.update(frames=m.get("frames"), poses=m.get("poses"),
               status=(m.get("estimator") or {}).get("status"),
               ate_sim3_cm=(m.get("ate_sim3") or {}).get("rmse_cm"))
    return res


def _usable(dataset: Path) -> tuple[int | None, str]:
    """Frames the dataset reader keeps and its warning (in a child: a clean logger)."""
    code = ("import logging, sys, io\n"
            "buf = io.StringIO(); logging.basicConfig(stream=buf, level=logging.WARNING)\n"
            "from nanoflie.analysis.dataset import load_euroc\n"
            "ds = load_euroc(sys.argv[1])\n"
            "print(len(ds.cam0) if ds.cam0 is not None else 0, ds.complete)\n"
            "print(buf.getvalue().strip().replace(chr(10), ' | '))\n")
    proc = subprocess.run([sys.executable, "-c", code, str(dataset)], env=ENV,
                          capture_output=True, text=True, timeout=120)
    if proc.returncode != 0:
        return None, proc.stderr.strip().splitlines()[-1][:300] if proc.stderr.strip() else ""
    first, _, warning = proc.stdout.partition("\n")
    return int(first.split()[0]), warning.strip()


def _progress_s(csv: Path) -> float:
    """Sim seconds the last whole row of an IMU csv is at (0 before the first row)."""
    try:
        with csv.open("rb") as f:
            f.seek(max(0, f.seek(0, os.SEEK_END) - 400))
            tail = f.read().decode("ascii", "replace")
    except OSError:
        return 0.0
    rows = [r for r in tail.split("\n")[:-1] if r and r[0].isdigit()]  # whole rows only
    return int(rows[-1].split(",", 1)[0]) * 1e-9 if rows else 0.0


def _one_kill(out: Path, kill_at_sim_s: float, duration: float, seed: int,
              scenario: str) -> dict:
    proc = _nanoflie(*_record_argv(out, duration, seed, scenario), stdout=subprocess.DEVNULL,
                     stderr=subprocess.DEVNULL)
    t0 = time.monotonic()
    imu = out / "mav0/imu0/data.csv"
    killed = False
    try:
        while proc.poll() is None and time.monotonic() - t0 < 900.0:
            if _progress_s(imu) >= kill_at_sim_s:
                os.kill(proc.pid, signal.SIGKILL)
                killed = True
                break
            time.sleep(0.01)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    run: dict = {"kill_at_sim_s": round(kill_at_sim_s, 3), "killed": killed,
                 "wall_s": round(time.monotonic() - t0, 2), "rc": proc.returncode,
                 "imu_at_kill_s": round(_progress_s(imu), 3)}
    root = out / "mav0"
    files = [p for p in root.rglob("*") if p.is_file()] if root.is_dir() else []
    doc = _manifest(root)
    if not files:
        run.update(phase="before_start", ok=True)  # nothing written, nothing to mark
        return run
    run["phase"] = "finished" if doc and doc.get("complete") is True else "recording"
    run["marked"] = doc is not None and "complete" in doc
    run["complete"] = None if doc is None else doc.get("complete")
    run["frames_listed"] = _rows(root / "cam0/data.csv")
    run["frames_usable"], run["reader_warning"] = _usable(out)
    run["slam"] = _slam(out, out.parent / f"{out.name}-slam")
    s = run["slam"]
    replayed = (s["rc"] in (0, 1) and not s["traceback"] and s.get("frames") is not None) or (
        run["frames_usable"] == 0 and s["rc"] == 2 and not s["traceback"])
    expect = f"incomplete recording, {run['frames_usable']} frames usable"
    warned = run["phase"] == "finished" or expect in run["reader_warning"]
    run["ok"] = bool(run["marked"] and replayed and warned)
    return run


def _rows(path: Path) -> int:
    try:
        return sum(1 for ln in path.read_text().splitlines() if ln and ln[0] != "#")
    except OSError:
        return 0


def kill_records(work: Path, runs: int, seed: int, duration: float, scenario: str) -> dict:
    rng = np.random.default_rng(seed)
    ref = work / "reference"
    t0 = time.monotonic()
    rc = _nanoflie(*_record_argv(ref, duration, 100, scenario)).wait(timeout=900)
    doc = _manifest(ref / "mav0") or {}
    out: dict = {"reference": {"rc": rc, "wall_s": round(time.monotonic() - t0, 2),
                               "complete": doc.get("complete"), "rows": doc.get("rows")}}
    kills = []
    for k in range(runs):
        at = float(rng.uniform(0.0, 1.0)) * duration
        kills.append(_one_kill(work / f"kill{k}", at, duration, k, scenario))
        print(json.dumps({"run": k, **{x: kills[-1].get(x) for x in (
            "kill_at_sim_s", "phase", "frames_usable", "ok")}}), file=sys.stderr, flush=True)
    out["kills"] = kills
    out["pass"] = rc == 0 and doc.get("complete") is True and all(r["ok"] for r in kills)
    return out


# -- sweep ------------------------------------------------------------------------------------

SWEEP = """\
name: killed
scenario: hover_mocap
overrides:
  - "mission.takeoff.settle_s=1.0"
  - "mission.segments=[{goal: [0.0, 0.0, 1.0], duration_s: 3.0, record: hover}]"
axes:
  pose_source.mocap.lag_s: [0.003, 0.05, 0.1]
seeds: [0, 1, 2]
"""


def _family(pid: int) -> list[int]:
    import psutil

    try:
        return [c.pid for c in psutil.Process(pid).children(recursive=True)]
    except psutil.NoSuchProcess:
        return []


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def kill_sweep(work: Path, timeout_s: float = 300.0) -> dict:
    spec = work / "killed.yaml"
    spec.write_text(SWEEP)
    out = work / "sweep"
    argv = ["sweep", str(spec), "--out", str(out), "--jobs", "2"]
    proc = _nanoflie(*argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.monotonic()
    family: list[int] = []
    while time.monotonic() - t0 < timeout_s and proc.poll() is None:
        family = sorted(set(family) | set(_family(proc.pid)))
        if list((out / "cells").glob("*.json")):
            break
        time.sleep(0.1)
    res: dict = {"first_cell_s": round(time.monotonic() - t0, 2)}
    if proc.poll() is not None:
        return res | {"pass": False, "error": "the sweep ended before it was killed"}
    family = sorted(set(family) | set(_family(proc.pid)))
    before = {p.name: p.stat().st_mtime_ns for p in (out / "cells").glob("*.json")}
    os.kill(proc.pid, signal.SIGKILL)
    t_kill = time.monotonic()
    proc.wait(timeout=10)
    while time.monotonic() - t_kill < 10.0 and any(_alive(p) for p in family):
        time.sleep(0.05)
    left = [p for p in family if _alive(p)]
    res.update(processes=len(family), cells_saved_before_kill=len(before),
               all_gone_after_s=None if left else round(time.monotonic() - t_kill, 2),
               left=left)
    for p in left:  # leave nothing behind
        os.kill(p, signal.SIGKILL)
    t1 = time.monotonic()
    rerun = subprocess.run([sys.executable, "-c", MAIN, *argv], env=ENV, capture_output=True,
                           text=True, timeout=900)
    m = re.search(r"(\d+) already done, (\d+) to fly", rerun.stdout)
    after = {p.name: p.stat().st_mtime_ns for p in (out / "cells").glob("*.json")}
    summary = json.loads((out / "summary.json").read_text()) if rerun.returncode == 0 else {}
    res["rerun"] = {"rc": rerun.returncode, "wall_s": round(time.monotonic() - t1, 2),
                    "already_done": int(m.group(1)) if m else None,
                    "flown": int(m.group(2)) if m else None,
                    "saved_cells_untouched": all(after.get(k) == v for k, v in before.items()),
                    "cells_in_summary": len(summary.get("cells", []))}
    r = res["rerun"]
    res["pass"] = (not left and res["all_gone_after_s"] <= 5.0 and r["rc"] == 0
                   and r["already_done"] is not None and r["already_done"] >= len(before)
                   and r["saved_cells_untouched"] and r["cells_in_summary"] == 9)
    return res


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", type=int, default=10)
    p.add_argument("--seed", type=int, default=0, help="seed of the kill times")
    p.add_argument("--duration", type=float, default=6.0, help="sim seconds per recording")
    p.add_argument("--scenario", default="hover_mocap")
    p.add_argument("--only", choices=("record", "sweep"), default=None)
    p.add_argument("--out", type=Path, default=None, help="write the JSON here too")
    p.add_argument("--keep", type=Path, default=None, help="work in this folder and keep it")
    a = p.parse_args()
    with tempfile.TemporaryDirectory(prefix="kill-record-") as tmp:
        work = a.keep or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        result: dict = {}
        if a.only in (None, "record"):
            result["record"] = kill_records(work / "record", a.runs, a.seed, a.duration,
                                            a.scenario)
        if a.only in (None, "sweep"):
            (work / "sweep").mkdir(parents=True, exist_ok=True)
            result["sweep"] = kill_sweep(work / "sweep")
    result["pass"] = all(v["pass"] for v in result.values())
    text = json.dumps(result, indent=1)
    if a.out is not None:
        a.out.write_text(text + "\n")
    print(text)
    return 0 if result["pass"] else 1


if __name__ == "__main__":
    sys.exit(main())
