"""The sweep file, its cells and a finished sweep, as data (``nanoflie sweep``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from nanoflie.core.config import bounded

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


@dataclass
class SweepResult:
    spec: SweepSpec
    cells: list[dict]  # one record per cell, grid order
    rows: list[dict]  # one row per grid point
    resumed: int
    failed: int
    out_dir: Path
