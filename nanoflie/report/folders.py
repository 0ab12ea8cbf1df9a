"""Run and sweep folders as the report reads them: what is in them, checked on read."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from nanoflie.core.errors import ScenarioError


@dataclass
class RunFolder:
    path: Path
    metrics: dict
    scenario: Any | None  # nanoflie.scenario.Scenario, when it could be loaded
    figures: dict[str, bytes] = field(default_factory=dict)  # caption -> PNG


@dataclass
class SweepFolder:
    path: Path
    summary: dict


def classify(paths: list[Path]) -> tuple[list[Path], list[Path]]:
    """Split folders into run folders and sweep folders; anything else is an input error."""
    runs, sweeps = [], []
    for p in paths:
        if (p / "metrics.json").is_file():
            runs.append(p)
        elif (p / "summary.json").is_file():
            sweeps.append(p)
        else:
            raise ScenarioError(
                "not a run folder (metrics.json) nor a sweep folder (summary.json)", file=str(p)
            )
    return runs, sweeps


def read_json(path: Path) -> dict:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError, RecursionError) as exc:  # RecursionError: nested too deep
        raise ScenarioError(f"cannot read JSON: {exc}", file=str(path)) from exc
    if not isinstance(data, dict):
        raise ScenarioError("expected a JSON object", file=str(path))
    return data


AXES = ("x", "y", "z", "xyz")
_NUMBER = (int, float, type(None))
# summary.json: what each row must hold for the sweep table and figure (key path, types).
_ROW_KEYS = (
    (("n",), _NUMBER),
    (("stable_fraction",), _NUMBER),
    *((("rmse_cm", a, "mean"), _NUMBER) for a in AXES),
    (("rmse_cm", "xyz", "std"), _NUMBER),
    (("max_xyz_cm", "mean"), _NUMBER),
    (("point",), dict),
)


def read_summary(path: Path) -> dict:
    """A sweep's ``summary.json``, its rows checked (a malformed one names the file and key)."""
    data = read_json(path)
    axes, rows = data.get("axes") or [], data.get("rows") or []
    if not isinstance(data.get("sweep") or {}, dict):
        raise ScenarioError("expected a JSON object", file=str(path), key="sweep")
    if not isinstance(axes, list) or not all(isinstance(a, str) for a in axes):
        raise ScenarioError("expected a list of key paths", file=str(path), key="axes")
    if not isinstance(rows, list):
        raise ScenarioError("expected a list of rows", file=str(path), key="rows")
    for i, row in enumerate(rows):
        for keys, kinds in _ROW_KEYS:
            node: Any = row
            for k in keys:
                node = node.get(k, _MISSING) if isinstance(node, dict) else _MISSING
            bad_number = kinds is _NUMBER and not _is_real(node)
            if node is _MISSING or isinstance(node, bool) or not isinstance(node, kinds) or (
                bad_number
            ):
                raise ScenarioError(
                    "missing or not a number" if kinds is _NUMBER else "missing or not an object",
                    file=str(path),
                    key=f"rows[{i}]." + ".".join(keys),
                )
        missing = [a for a in axes if a not in row["point"]]
        if missing:
            raise ScenarioError("missing", file=str(path), key=f"rows[{i}].point.{missing[0]}")
        _check_drawn_values(row, axes, str(path), f"rows[{i}]")
    limit = (data.get("sweep") or {}).get("unstable_rmse_cm")
    if limit is not None and (isinstance(limit, bool) or not _is_real(limit)):
        raise ScenarioError("expected a number", file=str(path), key="sweep.unstable_rmse_cm")
    return data


def _is_real(v: Any) -> bool:
    """None, or a number a float can hold (NaN and inf included; not 10**400)."""
    if v is None or isinstance(v, float):
        return True
    return isinstance(v, int) and abs(v) < 1e308


def _check_drawn_values(row: dict, axes: list[str], file: str, key: str) -> None:
    """What the sweep figure needs: scalar axis values (they group the lines), std >= 0."""
    std = row["rmse_cm"]["xyz"]["std"]
    if std is not None and std < 0:
        raise ScenarioError(f"must be >= 0, got {std}", file=file, key=f"{key}.rmse_cm.xyz.std")
    for a in axes:
        v = row["point"][a]
        if not (isinstance(v, (str, bool)) or _is_real(v)):
            raise ScenarioError(
                "expected a number, a string, true, false or null",
                file=file,
                key=f"{key}.point.{a}",
            )


_MISSING = object()


def scenario_of(run_dir: Path, name: str | None):
    """The run's scenario: ``scenario.yaml`` in the folder, else the bundled one by name."""
    from nanoflie.scenario import load_scenario

    for ref in (run_dir / "scenario.yaml", name):
        if ref is None or (isinstance(ref, Path) and not ref.is_file()):
            continue
        try:
            return load_scenario(str(ref))
        except ScenarioError:
            continue
    return None
