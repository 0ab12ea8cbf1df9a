"""Run a grid of scenario overrides x seeds and reduce it to a table (``nanoflie sweep``).

A sweep file names a base scenario, overrides applied to every cell, axes (a ``key.path`` and
its values; the grid is their Cartesian product), seeds and an optional duration. Each cell
(grid point x seed) is a pure function of the resolved scenario, the seed and the duration, so
the local process pool and Ray give the same numbers. A finished cell's metrics are saved as
``OUT/cells/<key>.json``, ``key`` a hash of the options the flight uses (the resolved
scenario: file, overrides and code defaults), the seed and the duration; a rerun skips them.
The table has, per grid point, the mean and sample std of the hover RMSE and the fraction of
stable seeds (a flight that stayed in control with a 3-D RMSE under ``unstable_rmse_cm``),
written as ``summary.json``, ``summary.csv`` and ``summary.md``.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from pathlib import Path
from typing import Any

from nanoflie.core.errors import ScenarioError
from nanoflie.sweep.executors import execute
from nanoflie.sweep.spec import CELL_SCHEMA, Cell, SweepResult, SweepSpec
from nanoflie.sweep.summary import (
    TABLE_COLUMNS,
    cell_is_stable,
    flat_rows,
    grid_points,
    reduce_cells,
    row_texts,
    short_name,
    write_json,
    write_summary,
)

# ----------------------------------------------------------------------------- loading


def resolve_sweep_path(name_or_path: str | Path) -> Path:
    p = Path(name_or_path)
    if p.is_file():
        return p
    from nanoflie.scenario import scenario_dir

    candidate = scenario_dir() / f"{p.stem}.yaml"
    if p.suffix in ("", ".yaml", ".yml") and candidate.is_file():
        return candidate
    bundled = sorted(q.name for q in scenario_dir().glob("sweep*.yaml"))
    raise ScenarioError(
        f"no such sweep file; allowed: a YAML path or one of {', '.join(bundled)}",
        file=str(name_or_path),
    )


def load_sweep(path: str | Path) -> SweepSpec:
    from nanoflie.core.config import from_dict, read_yaml_file
    from nanoflie.scenario import _name_is_a_folder_name

    path = resolve_sweep_path(path)
    raw = read_yaml_file(path, "sweep file")  # no aliases, no binary or huge file
    if not isinstance(raw, dict):
        raise ScenarioError("a sweep file must be a mapping", file=str(path))
    raw.setdefault("name", path.stem)
    if "scenario" not in raw:
        raise ScenarioError("missing the base scenario", file=str(path), key="scenario")
    spec = from_dict(SweepSpec, raw, file=str(path))
    for key, values in spec.axes.items():
        if not values:
            raise ScenarioError("an axis needs at least one value", file=str(path), key=key)
    if not spec.seeds:
        raise ScenarioError("list at least one seed", file=str(path), key="seeds")
    if any(seed < 0 for seed in spec.seeds):
        raise ScenarioError(
            f"seeds must be non-negative integers, got {min(spec.seeds)}",
            file=str(path),
            key="seeds",
        )
    _name_is_a_folder_name(spec, str(path))  # it names runs/<name>/, as a scenario's does
    scenario = Path(spec.scenario)
    if scenario.suffix in (".yaml", ".yml") and not scenario.is_absolute():
        beside = path.parent / scenario
        if beside.is_file():
            spec = _replace(spec, scenario=str(beside))
    return spec


def _replace(spec: SweepSpec, **changes: Any) -> SweepSpec:
    from dataclasses import replace

    return replace(spec, **changes)


def override_text(key: str, value: Any) -> str:
    """``key=value`` with the value written as JSON (which the YAML parser reads back)."""
    return f"{key}={json.dumps(value)}"


def used_options(scenario: Any) -> dict:
    """The resolved scenario without the options of pose sources and controllers it does not
    use (so that, say, a Kinect default changing does not invalidate a mocap sweep)."""
    from nanoflie.core.config import to_dict

    d = to_dict(scenario)
    ps, ctrl = d["pose_source"], d["controller"]
    d["pose_source"] = {k: ps[k] for k in ("kind", "mocap", ps["kind"]) if k in ps}
    d["controller"] = {k: ctrl[k] for k in ("kind", "setpoint_hz", ctrl["kind"]) if k in ctrl}
    d.pop("description", None)
    return d


def cell_key(scenario: Any, seed: int, duration_s: float | None) -> str:
    """Hash of what determines a cell's result: the options used, the seed, the duration."""
    blob = json.dumps(
        {
            "schema": CELL_SCHEMA,
            "scenario": used_options(scenario),
            "seed": int(seed),
            "duration_s": duration_s,
        },
        sort_keys=True,
        default=str,
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


def build_cells(spec: SweepSpec) -> list[Cell]:
    """Every grid point x seed, each scenario resolved (and validated) up front."""
    from nanoflie.scenario import load_scenario

    cells = []
    for point in grid_points(spec):
        overrides = tuple(spec.overrides) + tuple(override_text(k, v) for k, v in point)
        sc = load_scenario(spec.scenario, overrides)
        for seed in spec.seeds:
            cells.append(
                Cell(
                    index=len(cells),
                    point=point,
                    seed=int(seed),
                    overrides=overrides,
                    scenario=sc,
                    duration_s=spec.duration_s,
                    key=cell_key(sc, seed, spec.duration_s),
                )
            )
    return cells


# ----------------------------------------------------------------------------- sweep


def _load_cell(path: Path) -> dict | None:
    try:
        rec = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return rec if isinstance(rec, dict) and "metrics" in rec else None


def _resumed_records(cells: list[Cell], cell_dir: Path, resume: bool) -> dict[int, dict]:
    """The saved records of cells already flown, by cell index (none unless ``resume``)."""
    records: dict[int, dict] = {}
    for c in cells:
        rec = _load_cell(cell_dir / f"{c.key}.json") if resume else None
        if rec is not None:  # same resolved scenario and seed: label it with this grid
            records[c.index] = rec | {"point": dict(c.point), "overrides": list(c.overrides)}
    return records


def _cell_record(c: Cell, result: dict) -> dict:
    return {
        "key": c.key,
        "scenario": c.scenario.name,
        "point": dict(c.point),
        "seed": c.seed,
        "overrides": list(c.overrides),
        "duration_s": c.duration_s,
        "metrics": result["metrics"],
        "wall_s": round(result["wall_s"], 3),
    }


def _done_text(spec: SweepSpec, c: Cell, result: dict, elapsed_s: float) -> str:
    m = result["metrics"]
    xyz = (m.get("hover") or {}).get("rmse_cm", {}).get("xyz")
    state = "stable" if cell_is_stable(m, spec.unstable_rmse_cm) else "UNSTABLE"
    return (
        f"{_point_text(c.point)} seed {c.seed}: "
        f"xyz RMSE {_fmt(xyz)} cm, {state} ({result['wall_s']:.1f} s; "
        f"{elapsed_s:.0f} s elapsed)"
    )


def run_sweep(
    spec: SweepSpec,
    out_dir: Path,
    workers: int = 1,
    ray_address: str | None = None,
    resume: bool = True,
    echo=None,
) -> SweepResult:
    """Run the cells not already under ``out_dir/cells``, then write the summary files.

    ``echo(text)`` gets one progress line per finished cell.
    """
    cells = build_cells(spec)
    cell_dir = out_dir / "cells"
    cell_dir.mkdir(parents=True, exist_ok=True)
    records = _resumed_records(cells, cell_dir, resume)
    resumed = len(records)
    todo = [c for c in cells if c.index not in records]
    if echo is not None:
        echo(
            f"{spec.name}: {len(cells)} cells ({len(grid_points(spec))} grid points x "
            f"{len(spec.seeds)} seeds), {resumed} already done, {len(todo)} to fly"
            + (f" on Ray ({ray_address})" if ray_address else f" with {workers} worker(s)")
        )
    failed = 0
    t0 = time.perf_counter()
    jobs = [(c.scenario, c.seed, c.duration_s) for c in todo]
    for n, (i, result) in enumerate(execute(jobs, workers, ray_address), start=1):
        c = todo[i]
        if isinstance(result, BaseException):
            failed += 1
            if echo is not None:
                echo(f"[{n}/{len(todo)}] {_point_text(c.point)} seed {c.seed}: FAILED {result!r}")
            continue
        rec = _cell_record(c, result)
        write_json(cell_dir / f"{c.key}.json", rec)
        records[c.index] = rec
        if echo is not None:
            echo(f"[{n}/{len(todo)}] " + _done_text(spec, c, result, time.perf_counter() - t0))
    done = [records[c.index] for c in cells if c.index in records]
    rows = reduce_cells(spec, done)
    result = SweepResult(spec, done, rows, resumed, failed, out_dir)
    write_summary(result)
    return result


def _point_text(point) -> str:
    return " ".join(f"{short_name(k)}={v}" for k, v in point) or "(base)"


def _fmt(v: float | None, nd: int = 1) -> str:
    return "-" if v is None else f"{v:.{nd}f}"


# ----------------------------------------------------------------------------- CLI


def add_arguments(p) -> None:
    p.add_argument("file", help="a sweep YAML (e.g. scenarios/sweep_lag.yaml) or its name")
    p.add_argument(
        "--ray",
        default=None,
        metavar="ADDRESS",
        help="run on Ray: auto (join a running cluster, else start a local one), local, or "
        "a cluster address (needs the ray extra)",
    )
    p.add_argument(
        "--jobs",
        "--workers",
        dest="jobs",
        type=int,
        default=min(2, os.cpu_count() or 1),
        help="local worker processes (1: in this process); CPUs of a local Ray cluster",
    )
    p.add_argument("--out", type=Path, default=None, help="output folder (default runs/<name>/)")
    p.add_argument("--no-resume", action="store_true", help="rerun cells already finished")
    p.add_argument(
        "--force",
        action="store_true",
        help="write into --out even when it holds files of another run (overwriting them)",
    )
    p.add_argument("--quiet", action="store_true", help="no per-cell progress lines")


SWEEP_OUTPUTS = frozenset({"cells", "summary.json", "summary.csv", "summary.md",
                           "summary.json.tmp"})  # the last: a kill inside write_json


def is_sweep_folder(folder: Path, name: str) -> bool:
    """Whether ``folder`` holds only what a sweep writes (its ``cells/`` and summaries, as a
    finished or a killed run leaves them) and its ``summary.json``, if any, is sweep ``name``'s:
    the folder a rerun resumes."""
    if not {p.name for p in folder.iterdir()} <= SWEEP_OUTPUTS:
        return False
    if (folder / "cells").exists() and not (folder / "cells").is_dir():
        return False
    summary = folder / "summary.json"
    if not summary.exists():
        return True
    try:
        doc = json.loads(summary.read_text())
    except (OSError, UnicodeDecodeError, ValueError):
        return False
    sweep = doc.get("sweep") if isinstance(doc, dict) else None
    return isinstance(sweep, dict) and sweep.get("name") == name


def run(args) -> int:
    from rich.console import Console
    from rich.table import Table

    from nanoflie.core.config import check_out_dir

    if args.jobs < 1:
        raise ScenarioError(f"--jobs must be at least 1, got {args.jobs}", key="--jobs")
    con = Console()
    if not con.is_terminal:
        con = Console(width=120)  # logs: one line per cell
    spec = load_sweep(args.file)
    out = args.out or Path("runs") / spec.name
    # a file, not writable, or another run's folder: refused before any cell is flown
    check_out_dir(out, force=args.force, same_run=lambda d: is_sweep_folder(d, spec.name))
    result = run_sweep(
        spec,
        out,
        workers=args.jobs,
        ray_address=args.ray,
        resume=not args.no_resume,
        echo=None if args.quiet else (lambda s: con.print(s, highlight=False)),
    )
    t = Table(title=f"{spec.name}: {spec.scenario} x seeds {list(spec.seeds)} (cm)")
    for k in spec.axes:
        t.add_column(short_name(k), justify="right")
    for _, head in TABLE_COLUMNS:
        t.add_column(head, justify="right")
    for flat in flat_rows(spec, result.rows):
        t.add_row(*row_texts(spec, flat))
    con.print(t)
    con.print(f"results in {out}/ (summary.csv, summary.json, summary.md, cells/)")
    if result.failed:
        con.print(f"[red]{result.failed} cell(s) failed; rerun to retry them[/red]")
        return 1
    return 0
