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

import csv
import hashlib
import io
import itertools
import json
import math
import os
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from nanoflie.config import bounded
from nanoflie.errors import ScenarioError

CELL_SCHEMA = 1


@dataclass(frozen=True)
class SweepSpec:
    """A sweep file.

    Attributes:
        name: the sweep's name (default: the file's stem); the default output is runs/<name>/.
        scenario: base scenario name or YAML path (relative to the sweep file or the cwd).
        overrides: ``key.path=value`` applied to every cell before the axes.
        axes: ``{key.path: [values]}``; the grid is the product, in file order.
        seeds: the seeds flown at every grid point.
        duration_s: stop each flight after this much sim time (default: the whole mission).
        unstable_rmse_cm: a flight counts as unstable at or above this 3-D hover RMSE.
    """

    name: str
    scenario: str
    description: str = ""
    overrides: tuple[str, ...] = ()
    axes: dict[str, tuple[Any, ...]] = field(default_factory=dict)
    seeds: tuple[int, ...] = (0,)
    duration_s: float | None = bounded(None, 0.1, 36000.0)
    unstable_rmse_cm: float = bounded(40.0, 0.0, 1e6, "3-D hover RMSE that counts as unstable")


@dataclass(frozen=True)
class Cell:
    """One flight of the sweep: a grid point and a seed, with its resolved scenario."""

    index: int
    point: tuple[tuple[str, Any], ...]
    seed: int
    overrides: tuple[str, ...]
    scenario: Any  # nanoflie.scenario.Scenario (imported lazily)
    duration_s: float | None
    key: str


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
    import yaml

    from nanoflie.config import from_dict

    path = resolve_sweep_path(path)
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ScenarioError(f"invalid YAML: {exc}", file=str(path)) from exc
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
    from nanoflie.config import to_dict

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


def grid_points(spec: SweepSpec) -> list[tuple[tuple[str, Any], ...]]:
    keys = list(spec.axes)
    return [
        tuple(zip(keys, values, strict=True))
        for values in itertools.product(*(spec.axes[k] for k in keys))
    ]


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


# ----------------------------------------------------------------------------- running


def run_cell(scenario: Any, seed: int, duration_s: float | None) -> dict:
    """Fly one cell and return its metrics (without the wall-clock real-time factor)."""
    from nanoflie.flight import fly
    from nanoflie.outputs import compute_metrics

    t0 = time.perf_counter()
    metrics = compute_metrics(fly(scenario, seed=seed, duration_s=duration_s))
    metrics.pop("realtime_factor", None)
    return {"metrics": metrics, "wall_s": time.perf_counter() - t0}


def execute(
    jobs: Sequence[tuple[Any, int, float | None]],
    workers: int = 1,
    ray_address: str | None = None,
) -> Iterator[tuple[int, dict | BaseException]]:
    """Run :func:`run_cell` on each ``(scenario, seed, duration_s)``; yield (index, result).

    ``workers <= 1`` runs in this process; otherwise a spawn-context process pool. With
    ``ray_address`` the jobs are Ray tasks instead. Results come in completion order; a
    failed job yields its exception.
    """
    if ray_address is not None:
        yield from _execute_ray(jobs, workers, ray_address)
        return
    if workers <= 1 or len(jobs) <= 1:
        for i, job in enumerate(jobs):
            try:
                yield i, run_cell(*job)
            except Exception as exc:  # reported per cell by the caller
                yield i, exc
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        futures = {pool.submit(run_cell, *job): i for i, job in enumerate(jobs)}
        try:
            for fut in as_completed(futures):
                exc = fut.exception()
                yield futures[fut], (exc if exc is not None else fut.result())
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)
            raise


def _execute_ray(jobs, workers: int, address: str) -> Iterator[tuple[int, dict | BaseException]]:
    ray, started = ray_connect(address, workers)
    try:
        remote = ray.remote(num_cpus=1)(run_cell)
        refs = {remote.remote(*job): i for i, job in enumerate(jobs)}
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                try:
                    yield refs[ref], ray.get(ref)
                except Exception as exc:
                    yield refs[ref], exc
    finally:
        if started:
            ray.shutdown()


def ray_connect(address: str, cpus: int):
    """Connect to Ray: ``local`` starts a local cluster with ``cpus`` CPUs; ``auto`` joins a
    running cluster and starts a local one if there is none; anything else is an address.

    Returns ``(ray, started)``; ``started`` says whether this call initialised Ray.
    """
    import logging

    try:
        import ray
    except ModuleNotFoundError as exc:
        raise ScenarioError("--ray needs Ray: pip install 'nanoflie[ray]'", key="--ray") from exc
    if ray.is_initialized():
        return ray, False
    kw = {"include_dashboard": False, "log_to_driver": False, "logging_level": logging.ERROR}
    if address == "local":
        ray.init(num_cpus=max(1, cpus), **kw)
    elif address == "auto":
        try:
            ray.init(address="auto", **kw)
        except ConnectionError:
            ray.init(num_cpus=max(1, cpus), **kw)
    else:
        ray.init(address=address, **kw)
    return ray, True


# ----------------------------------------------------------------------------- sweep


def cell_is_stable(metrics: dict, unstable_rmse_cm: float) -> bool:
    hover = metrics.get("hover")
    if not metrics.get("stable") or not hover:
        return False
    xyz = hover["rmse_cm"]["xyz"]
    return xyz is not None and xyz < unstable_rmse_cm


def _load_cell(path: Path) -> dict | None:
    try:
        rec = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return rec if isinstance(rec, dict) and "metrics" in rec else None


def _write_json(path: Path, obj: Any) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2) + "\n")
    os.replace(tmp, path)


@dataclass
class SweepResult:
    spec: SweepSpec
    cells: list[dict]  # one record per cell, grid order
    rows: list[dict]  # one row per grid point
    resumed: int
    failed: int
    out_dir: Path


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
    records: dict[int, dict] = {}
    for c in cells:
        rec = _load_cell(cell_dir / f"{c.key}.json") if resume else None
        if rec is not None:  # same resolved scenario and seed: label it with this grid
            records[c.index] = rec | {"point": dict(c.point), "overrides": list(c.overrides)}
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
        rec = {
            "key": c.key,
            "scenario": c.scenario.name,
            "point": dict(c.point),
            "seed": c.seed,
            "overrides": list(c.overrides),
            "duration_s": c.duration_s,
            "metrics": result["metrics"],
            "wall_s": round(result["wall_s"], 3),
        }
        _write_json(cell_dir / f"{c.key}.json", rec)
        records[c.index] = rec
        if echo is not None:
            m = result["metrics"]
            xyz = (m.get("hover") or {}).get("rmse_cm", {}).get("xyz")
            state = "stable" if cell_is_stable(m, spec.unstable_rmse_cm) else "UNSTABLE"
            echo(
                f"[{n}/{len(todo)}] {_point_text(c.point)} seed {c.seed}: "
                f"xyz RMSE {_fmt(xyz)} cm, {state} ({result['wall_s']:.1f} s; "
                f"{time.perf_counter() - t0:.0f} s elapsed)"
            )
    done = [records[c.index] for c in cells if c.index in records]
    rows = reduce_cells(spec, done)
    result = SweepResult(spec, done, rows, resumed, failed, out_dir)
    write_summary(result)
    return result


def _point_text(point) -> str:
    return " ".join(f"{short_name(k)}={v}" for k, v in point) or "(base)"


def short_name(key: str) -> str:
    return key.rsplit(".", 1)[-1]


def _fmt(v: float | None, nd: int = 1) -> str:
    return "-" if v is None else f"{v:.{nd}f}"


def _stats(values: list[float]) -> dict:
    vals = [v for v in values if v is not None and math.isfinite(v)]
    if not vals:
        return {"mean": None, "std": None}
    n = len(vals)
    mean = sum(vals) / n
    std = math.sqrt(sum((v - mean) ** 2 for v in vals) / (n - 1)) if n > 1 else 0.0
    return {"mean": round(mean, 4), "std": round(std, 4)}


def reduce_cells(spec: SweepSpec, records: list[dict]) -> list[dict]:
    """One row per grid point (grid order): seeds flown, stable fraction, hover RMSE stats."""
    rows = []
    for point in grid_points(spec):
        pd = dict(point)
        group = [r for r in records if r["point"] == pd]
        hovers = [r["metrics"].get("hover") for r in group]
        rmse = {
            ax: _stats([h["rmse_cm"][ax] for h in hovers if h]) for ax in ("x", "y", "z", "xyz")
        }
        stable = [cell_is_stable(r["metrics"], spec.unstable_rmse_cm) for r in group]
        rows.append(
            {
                "point": pd,
                "n": len(group),
                "stable_fraction": round(sum(stable) / len(group), 4) if group else None,
                "rmse_cm": rmse,
                "max_xyz_cm": _stats([h["max_cm"]["xyz"] for h in hovers if h]),
                "failures": sorted(
                    {r["metrics"]["failure"] for r in group if r["metrics"].get("failure")}
                ),
            }
        )
    return rows


TABLE_COLUMNS = (  # RMSE and max in cm, means over seeds
    ("n", "seeds"),
    ("stable_fraction", "stable"),
    ("rmse_xyz_mean", "RMSE xyz"),
    ("rmse_xyz_std", "std"),
    ("rmse_x_mean", "RMSE x"),
    ("rmse_y_mean", "RMSE y"),
    ("rmse_z_mean", "RMSE z"),
    ("max_xyz_mean", "max xyz"),
)


def flat_rows(spec: SweepSpec, rows: list[dict]) -> list[dict]:
    """Rows as flat records: one column per axis, then :data:`TABLE_COLUMNS`."""
    out = []
    for r in rows:
        flat = {k: r["point"][k] for k in spec.axes}
        flat["n"] = r["n"]
        flat["stable_fraction"] = r["stable_fraction"]
        flat["rmse_xyz_mean"] = r["rmse_cm"]["xyz"]["mean"]
        flat["rmse_xyz_std"] = r["rmse_cm"]["xyz"]["std"]
        for ax in ("x", "y", "z"):
            flat[f"rmse_{ax}_mean"] = r["rmse_cm"][ax]["mean"]
        flat["max_xyz_mean"] = r["max_xyz_cm"]["mean"]
        out.append(flat)
    return out


def _cell_text(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.2f}" if abs(v) >= 0.01 or v == 0 else f"{v:g}"
    return str(v)


def row_texts(spec: SweepSpec, flat: dict) -> list[str]:
    """A flat row as text: axis values as written in the sweep file, metrics to 2 decimals."""
    return [str(flat[k]) for k in spec.axes] + [_cell_text(flat[k]) for k, _ in TABLE_COLUMNS]


def markdown_table(spec: SweepSpec, rows: list[dict]) -> str:
    heads = [short_name(k) for k in spec.axes] + [h for _, h in TABLE_COLUMNS]
    lines = ["| " + " | ".join(heads) + " |", "|" + "---|" * len(heads)]
    for flat in flat_rows(spec, rows):
        lines.append("| " + " | ".join(row_texts(spec, flat)) + " |")
    return "\n".join(lines) + "\n"


def write_summary(result: SweepResult) -> dict[str, Path]:
    spec, out = result.spec, result.out_dir
    from nanoflie.config import to_dict

    summary = {
        "sweep": to_dict(spec),
        "axes": list(spec.axes),
        "rows": result.rows,
        "cells": [
            {k: r[k] for k in ("key", "point", "seed")}
            | {
                "stable": cell_is_stable(r["metrics"], spec.unstable_rmse_cm),
                "hover": r["metrics"].get("hover"),
                "failure": r["metrics"].get("failure"),
            }
            for r in result.cells
        ],
    }
    paths = {"json": out / "summary.json", "csv": out / "summary.csv", "md": out / "summary.md"}
    _write_json(paths["json"], summary)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(spec.axes) + [k for k, _ in TABLE_COLUMNS])
    w.writeheader()
    for flat in flat_rows(spec, result.rows):
        w.writerow({k: ("" if v is None else v) for k, v in flat.items()})
    paths["csv"].write_text(buf.getvalue())
    title = f"# {spec.name}: {spec.scenario}, seeds {list(spec.seeds)}\n\n"
    note = (
        f"\nstable: fraction of seeds that stayed in control with a 3-D hover RMSE under "
        f"{spec.unstable_rmse_cm:g} cm; std is the sample std over seeds.\n"
    )
    paths["md"].write_text(title + markdown_table(spec, result.rows) + note)
    return paths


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
    p.add_argument("--quiet", action="store_true", help="no per-cell progress lines")


def run(args) -> int:
    from rich.console import Console
    from rich.table import Table

    if args.jobs < 1:
        raise ScenarioError(f"--jobs must be at least 1, got {args.jobs}", key="--jobs")
    con = Console()
    if not con.is_terminal:
        con = Console(width=120)  # logs: one line per cell
    spec = load_sweep(args.file)
    out = args.out or Path("runs") / spec.name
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
