"""Write one self-contained HTML page from run folders and sweep folders.

A run folder is what ``nanoflie fly`` writes (``metrics.json``, ``ground_truth.tum``,
``estimate.tum``, PNG figures); a sweep folder is what ``nanoflie sweep`` writes
(``summary.json``). The page has, with every PNG embedded as base64:

- per run, the 3-D and per-axis trajectory figures (thesis figs. 7.11-7.25): the run's own
  PNGs, or drawn from its TUM files and the named scenario's mission when they are missing;
- the hover table in the form of thesis Table 7.5 and the step tables of Tables 7.6-7.8;
- the per-stage estimator timing (fig. 7.10) of runs whose ``metrics.json`` has
  ``estimator.diagnostics`` (or its ``slam`` block) ``timing_ms``, ``stage_ms`` or
  ``stage_ms_mean``: ``{stage: [ms per frame] | {"mean", "p50", "p95", "max"} | mean ms}``;
- each sweep's table and a plot of hover RMSE against its first axis.
"""

from __future__ import annotations

import base64
import html
from pathlib import Path
from typing import Any

from nanoflie.core.errors import ScenarioError
from nanoflie.report.figures import (
    run_figures,
    stage_timing,
    sweep_figure,
    timing_bars,
    timing_summary,
)
from nanoflie.report.folders import (
    AXES,
    RunFolder,
    SweepFolder,
    classify,
    read_json,
    read_summary,
    scenario_of,
)

_STEP_KINDS = (("xy", "xy"), ("z_up", "+z"), ("z_down", "-z"))
_STEP_ROWS = (
    ("rise_time_s", "rise time [s]"),
    ("overshoot_cm", "overshoot [cm]"),
    ("convergence_s", "convergence [s]"),
    ("steady_state_cm", "steady-state error [cm]"),
)


def load_run(path: Path) -> RunFolder:
    metrics = read_json(path / "metrics.json")
    for key in ("scenario", "stable"):
        if key not in metrics:
            raise ScenarioError("missing in metrics.json", file=str(path), key=key)
    run = RunFolder(path, metrics, scenario_of(path, metrics.get("scenario")))
    run.figures = run_figures(run)
    return run


# ----------------------------------------------------------------------------- HTML

_CSS = """
body{font-family:system-ui,sans-serif;margin:24px;color:#222;max-width:1400px}
h1{margin-bottom:4px} h2{border-bottom:1px solid #ccc;padding-bottom:4px;margin-top:32px}
table{border-collapse:collapse;margin:8px 0 16px;font-size:13px}
th,td{border:1px solid #ccc;padding:3px 8px;text-align:right} th{background:#f3f3f3}
td.l,th.l{text-align:left} .bad{color:#b00;font-weight:600} .note{color:#666;font-size:12px}
.figs{display:flex;flex-wrap:wrap;gap:12px} figure{margin:0}
figure img{width:560px;max-width:100%;border:1px solid #ddd}
figcaption{font-size:12px;color:#555}
"""


def _e(x: Any) -> str:
    return html.escape(str(x))


def _num(v: Any, nd: int = 1) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.{nd}f}"
    return _e(v)


def _img(png: bytes, caption: str) -> str:
    data = base64.b64encode(png).decode("ascii")
    return (
        f'<figure><img alt="{_e(caption)}" src="data:image/png;base64,{data}">'
        f"<figcaption>{_e(caption)}</figcaption></figure>"
    )


def _source_columns(sc) -> list[str]:
    """Pose source, lag [ms], rate [Hz], noise [cm per axis] (mocap only)."""
    if sc is None:
        return ["-", "-", "-", "-"]
    kind = sc.pose_source.kind
    if kind in ("mocap", "truth"):
        m = sc.pose_source.mocap
        return [kind, f"{1000 * m.lag_s:g}", f"{m.rate_hz:g}", f"{100 * m.noise_std_m:g}"]
    return [kind, "-", "-", "-"]


def _table_order(run: RunFolder) -> tuple:
    """Rows as in Table 7.5: by pose source, then by lag, rate and noise (numerically)."""
    kind, *nums = _source_columns(run.scenario)
    values = [float(x) if x != "-" else -1.0 for x in nums]
    return (kind, *values, run.path.name)


def hover_table(runs: list[RunFolder]) -> str:
    head = (
        "<tr><th class=l rowspan=2>run</th><th class=l rowspan=2>pose source</th>"
        "<th rowspan=2>lag [ms]</th><th rowspan=2>rate [Hz]</th><th rowspan=2>noise [cm]</th>"
        "<th colspan=4>RMSE [cm]</th><th colspan=4>max [cm]</th><th rowspan=2>window [s]</th>"
        "</tr><tr>" + "".join(f"<th>{a}</th>" for a in AXES * 2) + "</tr>"
    )
    body = []
    for r in sorted(runs, key=_table_order):
        h = r.metrics.get("hover")
        if not h:
            continue
        cells = [f"<td class=l>{_e(r.path.name)}</td>"]
        src = _source_columns(r.scenario)
        cells.append(f"<td class=l>{_e(src[0])}</td>")
        cells += [f"<td>{_e(v)}</td>" for v in src[1:]]
        cells += [f"<td>{_num(h['rmse_cm'].get(a))}</td>" for a in AXES]
        if r.metrics.get("stable"):
            cells += [f"<td>{_num(h['max_cm'].get(a))}</td>" for a in AXES]
        else:
            why = r.metrics.get("failure") or "unstable"
            cells.append(f"<td colspan=4 class='l bad'>out of control: {_e(why)}</td>")
        cells.append(f"<td>{_num(h.get('window_s'))}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    if not body:
        return ""
    return (
        "<h2>Hover (thesis Table 7.5)</h2><table>" + head + "".join(body) + "</table>"
        "<p class=note>Error between the reference and the ground truth over the hover window. "
        "Pose-source settings come from the scenario named in metrics.json (a scenario.yaml "
        "in the run folder wins); noise is the per-axis standard deviation.</p>"
    )


def step_tables(runs: list[RunFolder]) -> str:
    parts = []
    for r in runs:
        w = r.metrics.get("waypoints")
        if not w:
            continue
        head = "<tr><th class=l></th>" + "".join(f"<th>{lbl}</th>" for _, lbl in _STEP_KINDS)
        rows = [head + "</tr>"]
        for key, label in _STEP_ROWS:
            vals = w.get(key) or {}
            nd = 2 if key.endswith("_s") else 1
            rows.append(
                f"<tr><td class=l>{label}</td>"
                + "".join(f"<td>{_num(vals.get(k), nd)}</td>" for k, _ in _STEP_KINDS)
                + "</tr>"
            )
        count = w.get("count") or {}
        reached = w.get("reached") or {}
        rows.append(
            "<tr><td class=l>steps (reached)</td>"
            + "".join(
                f"<td>{_e(count.get(k, '-'))} ({_e(reached.get(k, '-'))})</td>"
                for k, _ in _STEP_KINDS
            )
            + "</tr>"
        )
        src = _source_columns(r.scenario)[0]
        parts.append(f"<h3>{_e(r.path.name)} ({_e(src)})</h3><table>{''.join(rows)}</table>")
    if not parts:
        return ""
    return (
        "<h2>Steps (thesis Tables 7.6-7.8)</h2>" + "".join(parts) + "<p class=note>Means per "
        "step kind (thesis sec. 5.2.1): rise time to under 10 % of the initial error, overshoot "
        "past the goal, convergence into the band after the rise.</p>"
    )


def timing_section(runs: list[RunFolder]) -> str:
    parts = []
    for r in runs:
        timing = stage_timing(r.metrics)
        if not timing:
            continue
        cols = ("mean", "p50", "p95", "max")
        rows = ["<tr><th class=l>stage</th>" + "".join(f"<th>{c} [ms]</th>" for c in cols)]
        rows[0] += "</tr>"
        for stage, values in timing.items():
            summ = timing_summary(values)
            rows.append(
                f"<tr><td class=l>{_e(stage)}</td>"
                + "".join(f"<td>{_num(summ.get(k), 2)}</td>" for k in cols)
                + "</tr>"
            )
        fig = r.figures.get("timing (drawn)") or timing_bars(timing, r.metrics["scenario"])
        parts.append(
            f"<h3>{_e(r.path.name)}</h3><table>{''.join(rows)}</table>"
            + _img(fig, "per-stage time (fig. 7.10)")
        )
    return "<h2>Estimator timing (thesis fig. 7.10)</h2>" + "".join(parts) if parts else ""


def sweep_section(sweep: SweepFolder) -> str:
    from nanoflie.sweep.summary import TABLE_COLUMNS

    s = sweep.summary
    spec = s.get("sweep") or {}
    axes = s.get("axes") or []
    head = "".join(f"<th>{_e(a.rsplit('.', 1)[-1])}</th>" for a in axes)
    head += "".join(f"<th>{_e(h)}</th>" for _, h in TABLE_COLUMNS)
    rows = [f"<tr>{head}</tr>"]
    for r in s.get("rows") or []:
        vals = {
            "n": r["n"],
            "stable_fraction": r["stable_fraction"],
            "rmse_xyz_mean": r["rmse_cm"]["xyz"]["mean"],
            "rmse_xyz_std": r["rmse_cm"]["xyz"]["std"],
            "rmse_x_mean": r["rmse_cm"]["x"]["mean"],
            "rmse_y_mean": r["rmse_cm"]["y"]["mean"],
            "rmse_z_mean": r["rmse_cm"]["z"]["mean"],
            "max_xyz_mean": r["max_xyz_cm"]["mean"],
        }
        bad = r["stable_fraction"] is not None and r["stable_fraction"] < 1.0
        cells = "".join(f"<td>{_e(r['point'][a])}</td>" for a in axes)
        cells += "".join(
            f"<td{' class=bad' if bad and k == 'stable_fraction' else ''}>"
            f"{_num(vals[k], 2 if k == 'stable_fraction' else 1)}</td>"
            for k, _ in TABLE_COLUMNS
        )
        rows.append(f"<tr>{cells}</tr>")
    fig = sweep_figure(s)
    title = f"Sweep {spec.get('name', sweep.path.name)}: {spec.get('scenario', '')}"
    return (
        f"<h2>{_e(title)}</h2><p class=note>seeds {_e(spec.get('seeds'))}; RMSE and max in cm, "
        f"means over seeds; stable: fraction of seeds in control with a 3-D RMSE under "
        f"{_e(spec.get('unstable_rmse_cm'))} cm.</p><table>{''.join(rows)}</table>"
        + (_img(fig, "hover RMSE against " + axes[0]) if fig else "")
    )


def build_html(runs: list[RunFolder], sweeps: list[SweepFolder], title: str) -> str:
    parts = [
        f"<!doctype html><html><head><meta charset='utf-8'><title>{_e(title)}</title>"
        f"<style>{_CSS}</style></head><body><h1>{_e(title)}</h1>"
        f"<p class=note>{len(runs)} run(s), {len(sweeps)} sweep(s)</p>"
    ]
    parts.append(hover_table(runs))
    parts.append(step_tables(runs))
    parts.append(timing_section(runs))
    for sw in sweeps:
        parts.append(sweep_section(sw))
    if runs:
        parts.append("<h2>Trajectories (thesis figs. 7.11-7.25)</h2>")
    for r in runs:
        state = "stable" if r.metrics.get("stable") else "UNSTABLE"
        parts.append(
            f"<h3>{_e(r.path.name)}: {_e(r.metrics['scenario'])}, seed "
            f"{_e(r.metrics.get('seed'))}, {state}</h3><div class=figs>"
        )
        for caption, png in r.figures.items():
            if caption != "timing (drawn)":
                parts.append(_img(png, caption))
        parts.append("</div>")
    parts.append("</body></html>\n")
    return "".join(parts)


def write_report(paths: list[Path], out: Path, title: str = "nanoflie report") -> Path:
    run_dirs, sweep_dirs = classify(paths)
    runs = [load_run(p) for p in run_dirs]
    sweeps = [SweepFolder(p, read_summary(p / "summary.json")) for p in sweep_dirs]
    if out.suffix.lower() not in (".html", ".htm"):
        out = out / "report.html"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(build_html(runs, sweeps, title))
    return out


def add_arguments(p) -> None:
    p.add_argument("dirs", nargs="+", type=Path, metavar="RUN_DIR", help="run or sweep folders")
    p.add_argument(
        "--out", type=Path, default=Path("report.html"), help="HTML file, or a folder for it"
    )
    p.add_argument("--title", default="nanoflie report")


def run(args) -> int:
    out = write_report(list(args.dirs), args.out, args.title)
    print(f"wrote {out} ({out.stat().st_size / 1024:.0f} KiB)")
    return 0
