"""The repository stands alone: its docs are generated or in docs/, and nothing points outside.

A user who clones nanoflie has the repository and nothing else, so no file may cite a path
outside it (a sibling ``shared`` folder, its FACTS/DESIGN/CRTP/STYLE pages, a copy of the
thesis text); the numbers and conventions live in ``docs/facts.md`` and ``docs/design.md``.
``docs/scenarios.md`` is rendered from the scenario dataclasses and must match them.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from nanoflie.commands.scenario_docs import REGENERATE, render

pytestmark = pytest.mark.system

ROOT = Path(__file__).resolve().parents[2]
THIS = Path(__file__).resolve()

# Byte strings that only a pointer outside the repository contains. The upper-case page
# names are those of the workspace's notes; the repository's own pages are docs/*.md.
OUTSIDE = (
    b"../shared",
    b"shared/FACTS",
    b"shared/DESIGN",
    b"shared/STYLE",
    b"shared/CRTP",
    b"shared/reference",
    b"shared/data",
    b"/work/shared",
    b"reference/thesis.txt",
    b"FACTS.md",
    b"DESIGN.md",
    b"STYLE.md",
    b"CRTP.md",
)


def test_scenario_reference_is_up_to_date():
    committed = (ROOT / "docs" / "scenarios.md").read_text(encoding="utf-8")
    assert committed == render(), f"docs/scenarios.md is stale; regenerate it: {REGENERATE}"


def _repo_files() -> list[Path]:
    """Files git tracks or would add (not ignored), or skip when git cannot say."""
    if shutil.which("git") is None:
        pytest.skip("git is not installed")
    proc = subprocess.run(
        ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        cwd=ROOT,
        capture_output=True,
        check=False,
    )
    if proc.returncode != 0:
        pytest.skip(f"not a git checkout: {proc.stderr.decode(errors='replace').strip()}")
    names = sorted({n for n in proc.stdout.decode().split("\0") if n})
    return [ROOT / n for n in names]


def test_no_file_points_outside_the_repository():
    offenders = []
    for path in _repo_files():
        if path.is_symlink() or not path.is_file() or path.resolve() == THIS:
            continue
        data = path.read_bytes()
        for lineno, line in enumerate(data.splitlines(), 1):
            hits = [p.decode() for p in OUTSIDE if p in line]
            if hits:
                offenders.append(f"{path.relative_to(ROOT)}:{lineno}: {', '.join(hits)}")
    assert not offenders, (
        "these lines point outside the repository; cite docs/facts.md or docs/design.md "
        "(with the section) instead:\n" + "\n".join(offenders)
    )


def test_reference_shows_bounds_choices_and_docs():
    text = render()
    assert (
        "| `vehicle.motors.thrust_scale` | float | `0.42` | `0.05 .. 5.0` "
        "| multiplies the CF2 legacy-prop curve |" in text
    )
    kinds = '`"mocap", "truth", "kinect", "vislam"`'
    assert f'| `pose_source.kind` | str | `"mocap"` | {kinds} |' in text
    assert "| `mission.segments[].goal` | list of 3 float | *required* |" in text
