"""Reduce finished sweep cells to a table and write ``summary.json``, ``.csv`` and ``.md``."""

from __future__ import annotations

import csv
import io
import itertools
import json
import math
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from nanoflie.sweep.spec import SweepResult, SweepSpec

__all__ = [
    "TABLE_COLUMNS",
    "cell_is_stable",
    "flat_rows",
    "grid_points",
    "markdown_table",
    "reduce_cells",
    "row_texts",
    "short_name",
    "write_json",
    "write_summary",
]


def grid_points(spec: SweepSpec) -> list[tuple[tuple[str, Any], ...]]:
    """The grid: the Cartesian product of the axes, in file order."""
    keys = list(spec.axes)
    return [
        tuple(zip(keys, values, strict=True))
        for values in itertools.product(*(spec.axes[k] for k in keys))
    ]


def short_name(key: str) -> str:
    return key.rsplit(".", 1)[-1]


def cell_is_stable(metrics: dict, unstable_rmse_cm: float) -> bool:
    hover = metrics.get("hover")
    if not metrics.get("stable") or not hover:
        return False
    xyz = hover["rmse_cm"]["xyz"]
    return xyz is not None and xyz < unstable_rmse_cm


def write_json(path: Path, obj: Any) -> None:
    """Write ``obj`` as indented JSON, atomically (a temporary file, then a rename)."""
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2) + "\n")
    os.replace(tmp, path)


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
    from nanoflie.core.config import to_dict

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
    write_json(paths["json"], summary)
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
