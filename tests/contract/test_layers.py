"""The package graph: layers import only downward, and the three middle packages not each other.

From the bottom up (docs/design.md, "Layers"):

0. base: messages, ports, config, errors, constants, the jit shim, the PID kernel, rotation and
   camera geometry, trajectories;
1. models: the MJCF vehicles and rooms;
2. ``sim`` (the world, the vehicle and its onboard firmware, the sensors), ``estimation``
   (off-board estimators) and ``control`` (off-board controllers), none importing another;
3. wiring: the scenario, the pose sources that join sensors to estimators, metrics, datasets;
4. ``hardware``: the adapters for a real vehicle, camera, Kinect and motion capture;
5. applications: the flight loop, the CLI, serve, sweep, report, regress, the envs, viz.

The graph comes from grimp (the engine of import-linter), so it sees every import a tool sees,
lazy ones inside functions included.
"""

from __future__ import annotations

import copy

import pytest

grimp = pytest.importorskip("grimp")

BASE = (
    "nanoflie.messages",
    "nanoflie.ports",
    "nanoflie.config",
    "nanoflie.errors",
    "nanoflie.constants",
    "nanoflie.jit",
    "nanoflie.pid",
    "nanoflie.rng",
    "nanoflie.geometry",
    "nanoflie.trajectory",
)
WIRING = (
    "nanoflie.scenario",
    "nanoflie.sources",
    "nanoflie.metrics",
    "nanoflie.dataset",
    "nanoflie.assemble",
)

# (rank, name): a module may import modules of a lower rank, and of its own layer only.
LAYERS: list[tuple[int, str, tuple[str, ...]]] = [
    (0, "base", BASE),
    (1, "models", ("nanoflie.models",)),
    (2, "sim", ("nanoflie.sim",)),
    (2, "estimation", ("nanoflie.estimation",)),
    (2, "control", ("nanoflie.control",)),
    (3, "wiring", WIRING),
    (4, "hardware", ("nanoflie.hardware",)),
]
APPS = (5, "apps")


def layer_of(module: str) -> tuple[int, str]:
    for rank, name, prefixes in LAYERS:
        if any(module == p or module.startswith(p + ".") for p in prefixes):
            return rank, name
    return APPS


def forbidden_imports(graph) -> list[str]:
    """Every direct import that goes up a layer or across to a sibling of the same rank."""
    bad = []
    for importer in sorted(graph.modules):
        rank, name = layer_of(importer)
        for imported in sorted(graph.find_modules_directly_imported_by(importer)):
            rank2, name2 = layer_of(imported)
            if rank2 > rank or (rank2 == rank and name2 != name):
                details = graph.get_import_details(importer=importer, imported=imported)
                lines = ", ".join(str(d["line_number"]) for d in details)
                bad.append(f"{importer} ({name}) imports {imported} ({name2}), line {lines}")
    return bad


@pytest.fixture(scope="module")
def graph():
    return grimp.build_graph("nanoflie", cache_dir=None)


def test_layers_import_only_downward(graph):
    assert forbidden_imports(graph) == []


def test_every_module_has_a_place_the_graph_sees(graph):
    import pathlib

    import nanoflie

    root = pathlib.Path(nanoflie.__file__).parent
    files = {
        ".".join(("nanoflie",) + p.relative_to(root).with_suffix("").parts).removesuffix(
            ".__init__"
        )
        for p in root.rglob("*.py")
    }
    assert files == set(graph.modules)


def test_the_contract_catches_a_violation(graph):
    graph = copy.deepcopy(graph)
    graph.add_import(
        importer="nanoflie.sim.world",
        imported="nanoflie.flight",
        line_number=1,
        line_contents="from nanoflie.flight import fly",
    )
    graph.add_import(
        importer="nanoflie.control.position",
        imported="nanoflie.sim.world",
        line_number=2,
        line_contents="import nanoflie.sim.world",
    )
    bad = forbidden_imports(graph)
    assert any(b.startswith("nanoflie.sim.world (sim) imports nanoflie.flight (apps)") for b in bad)
    assert any("nanoflie.control.position (control) imports nanoflie.sim.world" in b for b in bad)
