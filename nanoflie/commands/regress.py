"""Compare a fixed suite of short seeded flights with ``scenarios/baselines.json``.

Each suite entry is a scenario, overrides, seeds and a duration (or a hover time after the
take-off); its metrics are averaged over the seeds (``stable`` only if every seed was). The
baselines file holds, per suite, each entry's spec and metrics, plus per-metric tolerances:
``{glob: {"abs": a, "rel": r}}``, the first matching glob wins. A
metric matching a glob is compared (every one of them is lower-is-better): it regresses when
``new - old > abs + rel * |old|``. Exit 1 on a regression, a newly unstable entry, a missing
metric or an entry without a baseline (or whose spec changed); ``--update`` rewrites the suite's
baselines and shows the diff.
"""

from __future__ import annotations

import fnmatch
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from nanoflie.core.errors import ScenarioError

BASELINES_SCHEMA = 1

# The first five legs of the waypoint circuit: xy steps, a 1 m climb and a 1 m descent.
WAYPOINTS_5 = (
    "mission.segments=[{goal: [-1.25, -1.25, 1.0], duration_s: 8.0, record: steps},"
    " {goal: [1.25, -1.25, 1.0], duration_s: 8.0, record: steps},"
    " {goal: [1.25, -1.25, 2.0], duration_s: 8.0, record: steps},"
    " {goal: [1.25, 1.25, 2.0], duration_s: 8.0, record: steps},"
    " {goal: [1.25, 1.25, 1.0], duration_s: 8.0, record: steps}]",
)


@dataclass(frozen=True)
class Entry:
    """One suite entry: fly ``scenario`` with ``overrides`` for each seed."""

    name: str
    scenario: str
    overrides: tuple[str, ...] = ()
    seeds: tuple[int, ...] = (0,)
    duration_s: float | None = None  # stop after this much sim time
    hover_s: float | None = None  # or: stop this long after take-off (a hover segment first)

    def spec(self) -> dict:
        return {
            "scenario": self.scenario,
            "overrides": list(self.overrides),
            "seeds": list(self.seeds),
            "duration_s": self.duration_s,
            "hover_s": self.hover_s,
        }

    def flight_duration_s(self, sc) -> float | None:
        if self.hover_s is None:
            return self.duration_s
        to = sc.mission.takeoff
        t = to.wait_calibration_s + to.ramp_s + to.settle_s + self.hover_s
        return t if self.duration_s is None else min(t, self.duration_s)


# Add an entry with one line; then run `nanoflie regress --update` and commit baselines.json.
SUITES: dict[str, tuple[Entry, ...]] = {
    "default": (
        Entry("hover_mocap", "hover_mocap", hover_s=12.0, seeds=(0, 1, 2)),
        Entry("hover_mocap_lag75", "hover_mocap_lag75", hover_s=12.0, seeds=(0, 1, 2)),
        Entry("waypoints_mocap", "waypoints_mocap", WAYPOINTS_5, seeds=(0,)),
        Entry("hover_kinect", "hover_kinect", hover_s=12.0, seeds=(0,)),
        Entry("hover_vislam", "hover_vislam", hover_s=15.0, seeds=(0,)),
    ),
    # A few seconds of flight, for the tests of this command.
    "smoke": (
        Entry("hover_mocap_smoke", "hover_mocap", ("mission.takeoff.settle_s=3.0",), hover_s=6.0),
    ),
}

DEFAULT_TOLERANCES: dict[str, dict[str, float]] = {
    "hover.rmse_cm.*": {"abs": 0.5, "rel": 0.15},
    "hover.max_cm.xyz": {"abs": 1.5, "rel": 0.25},
    "waypoints.rise_time_s.*": {"abs": 0.1, "rel": 0.15},
    "waypoints.overshoot_cm.*": {"abs": 2.0, "rel": 0.2},
    "waypoints.convergence_s.*": {"abs": 0.3, "rel": 0.25},
    "estimator.ate_rmse_cm": {"abs": 0.3, "rel": 0.15},
}


def default_baselines_path() -> Path:
    from nanoflie.scenario import scenario_dir

    return scenario_dir() / "baselines.json"


def flatten(metrics: dict, prefix: str = "") -> dict[str, Any]:
    """``{"hover": {"rmse_cm": {"x": 1}}}`` -> ``{"hover.rmse_cm.x": 1}`` (numbers and None)."""
    out: dict[str, Any] = {}
    for k, v in metrics.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, key + "."))
        elif v is None or (isinstance(v, (int, float)) and not isinstance(v, bool)):
            out[key] = v
    return out


def tolerance_for(path: str, tolerances: dict[str, dict[str, float]]) -> dict | None:
    for pattern, tol in tolerances.items():
        if fnmatch.fnmatchcase(path, pattern):
            return tol
    return None


def entry_metrics(per_seed: list[dict], tolerances: dict) -> dict[str, Any]:
    """The compared metrics of an entry: the mean over seeds (None if any seed lacks it)."""
    flats = [flatten(m) for m in per_seed]
    keys = sorted({k for f in flats for k in f if tolerance_for(k, tolerances)})
    out: dict[str, Any] = {"stable": all(bool(m.get("stable")) for m in per_seed)}
    for k in keys:
        vals = [f.get(k) for f in flats]
        ok = all(v is not None and math.isfinite(v) for v in vals)
        out[k] = round(sum(vals) / len(vals), 4) if ok else None
    return out


def fly_entry(entry: Entry, extra: tuple[str, ...] = (), workers: int = 1) -> list[dict]:
    """Metrics of each seed of ``entry`` (``extra`` overrides applied last)."""
    from nanoflie.scenario import load_scenario
    from nanoflie.sweep.executors import execute

    sc = load_scenario(entry.scenario, tuple(entry.overrides) + tuple(extra))
    jobs = [(sc, seed, entry.flight_duration_s(sc)) for seed in entry.seeds]
    results: dict[int, dict] = {}
    for i, res in execute(jobs, workers):
        if isinstance(res, BaseException):
            raise res
        results[i] = res["metrics"]
    return [results[i] for i in range(len(jobs))]


@dataclass(frozen=True)
class Row:
    entry: str
    metric: str
    old: Any
    new: Any
    status: str  # ok, improved, REGRESSED, UNSTABLE, MISSING, new, NO BASELINE, SPEC CHANGED

    @property
    def failed(self) -> bool:
        return self.status in ("REGRESSED", "UNSTABLE", "MISSING", "NO BASELINE", "SPEC CHANGED")


def compare(
    name: str, old: dict | None, new: dict[str, Any], spec: dict, tolerances: dict
) -> list[Row]:
    """Rows for one entry: ``old`` is its baseline record (``{"spec", "metrics"}``) or None."""
    if old is None:
        return [Row(name, "(entry)", None, None, "NO BASELINE")]
    rows = []
    if old.get("spec") != spec:
        rows.append(Row(name, "(spec)", None, None, "SPEC CHANGED"))
    om = old.get("metrics", {})
    was, now = bool(om.get("stable")), bool(new.get("stable"))
    rows.append(Row(name, "stable", was, now, "UNSTABLE" if was and not now else "ok"))
    for key in sorted(set(om) | set(new)):
        if key == "stable":
            continue
        tol = tolerance_for(key, tolerances)
        if tol is None:
            continue
        a, b = om.get(key), new.get(key)
        if a is None and b is None:
            status = "ok"
        elif b is None:
            status = "MISSING"
        elif a is None:
            status = "new"
        else:
            margin = float(tol.get("abs", 0.0)) + float(tol.get("rel", 0.0)) * abs(a)
            status = "REGRESSED" if b - a > margin else ("improved" if a - b > margin else "ok")
        rows.append(Row(name, key, a, b, status))
    return rows


MAX_BASELINES_BYTES = 16 << 20


def load_baselines(path: Path) -> dict:
    """The baselines file, its shape checked (a malformed one names the file and the key)."""
    from nanoflie.core.config import read_text_file

    if not path.exists():
        return {"schema": BASELINES_SCHEMA, "tolerances": dict(DEFAULT_TOLERANCES), "suites": {}}
    text = read_text_file(path, "baselines file", max_bytes=MAX_BASELINES_BYTES)
    try:
        data = json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise ScenarioError(f"invalid JSON: {exc}", file=str(path)) from None
    if not isinstance(data, dict) or not isinstance(data.get("suites", {}), dict):
        raise ScenarioError("expected {schema, tolerances, suites}", file=str(path))
    tols = data.setdefault("tolerances", dict(DEFAULT_TOLERANCES))
    if not isinstance(tols, dict):
        raise ScenarioError("expected {glob: tolerance}", file=str(path), key="tolerances")
    for pattern, tol in tols.items():
        if not isinstance(tol, dict) or set(tol) - {"abs", "rel"} or not all(
            _is_number(v) and v >= 0 for v in tol.values()
        ):
            raise ScenarioError(
                'a tolerance is {"abs": number >= 0, "rel": number >= 0}',
                file=str(path),
                key=pattern,
            )
    for suite, entries in data.setdefault("suites", {}).items():
        _check_suite(entries, str(path), f"suites.{suite}")
    return data


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _check_suite(entries: Any, file: str, key: str) -> None:
    """``{entry: {"spec": {...}, "metrics": {metric: number, bool or null}}}``."""
    if not isinstance(entries, dict):
        raise ScenarioError("expected {entry: {spec, metrics}}", file=file, key=key)
    for name, record in entries.items():
        metrics = record.get("metrics", {}) if isinstance(record, dict) else None
        if not isinstance(metrics, dict):
            raise ScenarioError("expected {spec, metrics}", file=file, key=f"{key}.{name}")
        for metric, v in metrics.items():
            if not (v is None or isinstance(v, bool) or _is_number(v)):
                raise ScenarioError(
                    "expected a number, true, false or null",
                    file=file,
                    key=f"{key}.{name}.metrics.{metric}",
                )


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "NO"
    return f"{v:.3f}" if isinstance(v, float) else str(v)


def _delta(a: Any, b: Any) -> str:
    if isinstance(a, bool) or isinstance(b, bool) or a is None or b is None:
        return ""
    return f"{b - a:+.3f}"


_STYLE = {"ok": "", "improved": "green", "new": "cyan"}


def _tol_text(metric: str, tolerances: dict) -> str:
    tol = tolerance_for(metric, tolerances)
    if tol is None:
        return ""
    return f"{tol.get('abs', 0.0):g} + {100 * tol.get('rel', 0.0):g}%"


def print_rows(rows: list[Row], title: str, console, tolerances: dict) -> None:
    from rich.table import Table

    t = Table(title=title)
    t.add_column("entry", no_wrap=True)
    t.add_column("metric", no_wrap=True)
    for col in ("old", "new", "delta", "tolerance"):
        t.add_column(col, justify="right", no_wrap=True)
    t.add_column("status", no_wrap=True)
    for r in rows:
        style = _STYLE.get(r.status, "bold red")
        t.add_row(
            r.entry,
            r.metric,
            _fmt(r.old),
            _fmt(r.new),
            _delta(r.old, r.new),
            _tol_text(r.metric, tolerances),
            f"[{style}]{r.status}[/]" if style else r.status,
        )
    console.print(t)


def add_arguments(p) -> None:
    p.add_argument("--update", action="store_true", help="rewrite the baselines, show the diff")
    p.add_argument("--suite", default="default", help=f"one of {', '.join(SUITES)}")
    p.add_argument("--jobs", type=int, default=1, help="worker processes per entry's seeds")
    p.add_argument(
        "--baselines", type=Path, default=None, help="baselines file (default scenarios/...)"
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY.PATH=VALUE",
        help="override every entry (e.g. to see a gain change fail the suite)",
    )


def _check_args(args, path: Path) -> None:
    """What would otherwise fail only after flights: the overrides of every entry, and a
    baselines file ``--update`` cannot write."""
    from nanoflie.core.config import check_out_dir
    from nanoflie.scenario import load_scenario

    for entry in SUITES[args.suite]:
        load_scenario(entry.scenario, tuple(entry.overrides) + tuple(args.set))
    if path.is_dir():
        raise ScenarioError("is a folder; allowed: a JSON file", file=str(path), key="--baselines")
    if args.update:
        check_out_dir(path.parent, force=True, flag="--baselines")


def run(args) -> int:
    import time

    from rich.console import Console

    if args.suite not in SUITES:
        raise ScenarioError(f"unknown suite; allowed: {', '.join(SUITES)}", key="--suite")
    if args.jobs < 1:
        raise ScenarioError(f"--jobs must be at least 1, got {args.jobs}", key="--jobs")
    path = args.baselines or default_baselines_path()
    data = load_baselines(path)
    _check_args(args, path)
    con = Console()
    if not con.is_terminal:
        con = Console(width=120)  # CI logs: room for the metric names
    tolerances = data["tolerances"]
    old_suite = data["suites"].get(args.suite, {})
    new_suite: dict[str, dict] = {}
    rows: list[Row] = []
    t0 = time.perf_counter()
    for entry in SUITES[args.suite]:
        t1 = time.perf_counter()
        per_seed = fly_entry(entry, tuple(args.set), args.jobs)
        metrics = entry_metrics(per_seed, tolerances)
        con.print(
            f"{entry.name}: {len(entry.seeds)} seed(s) in {time.perf_counter() - t1:.1f} s",
            highlight=False,
        )
        for seed, m in zip(entry.seeds, per_seed, strict=True):
            if not m.get("stable"):
                con.print(f"  seed {seed}: {m.get('failure')}", highlight=False)
        new_suite[entry.name] = {"spec": entry.spec(), "metrics": metrics}
        rows += compare(entry.name, old_suite.get(entry.name), metrics, entry.spec(), tolerances)
    for gone in sorted(set(old_suite) - set(new_suite)):
        rows.append(Row(gone, "(entry)", None, None, "removed" if args.update else "stale"))
    elapsed = time.perf_counter() - t0
    if args.update:
        data["schema"] = BASELINES_SCHEMA
        data["suites"][args.suite] = new_suite
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(data, indent=2) + "\n")
        changed = [r for r in rows if r.old != r.new or r.status != "ok"]
        print_rows(changed, f"baselines of suite '{args.suite}': changes", con, tolerances)
        con.print(f"{len(rows) - len(changed)} metric(s) unchanged; wrote {path} ({elapsed:.1f} s)")
        return 0
    print_rows(rows, f"regress suite '{args.suite}' against {path}", con, tolerances)
    failed = [r for r in rows if r.failed]
    if failed:
        con.print(
            f"[bold red]{len(failed)} failure(s)[/] in {elapsed:.1f} s; if the change is "
            "intended, run `nanoflie regress --update` and commit the baselines"
        )
        return 1
    con.print(f"[green]no regressions[/] ({elapsed:.1f} s)")
    return 0
