"""The package graph: layers import only downward, and siblings of one rank not each other.

From the bottom up (docs/design.md, "Layers"):

0. ``core``: messages, ports, errors, constants, options loading, random streams, the jit shim,
   rotation and camera geometry;
1. ``firmware`` (the Crazyflie's own code, no simulator in it) and ``models`` (MJCF);
2. ``sim`` (the world, the vehicle running the firmware, the sensors), ``estimation``,
   ``control``, ``crtp`` (the CRTP peer), ``wire`` (side-stream formats) and ``analysis``
   (metrics, trajectories, datasets, figures);
3. ``scenario`` (the schema of a scenario file) and ``hardware`` (real vehicle, camera, Kinect
   and motion capture);
4. ``pose_sources``: the glue that joins a sensor stream, simulated or real, to an estimator;
5. ``flight``: the one loop, the mission, the assembler, flight in simulation and on hardware;
6. the applications built on a flight: ``envs``, ``serve``, ``sweep``, ``viz``;
7. ``report``;
8. ``commands`` (one module per ``nanoflie X``);
9. the package root and ``__main__``.

The graph comes from grimp (the engine of import-linter), so it sees every import a tool sees,
lazy ones inside functions and ``TYPE_CHECKING`` ones included; the package graph has no circle.
"""

from __future__ import annotations

import copy

import pytest

pytestmark = pytest.mark.system

grimp = pytest.importorskip("grimp")

# (rank, name): a module may import modules of a lower rank, and of its own package only.
RANKS: dict[str, int] = {
    "core": 0,
    "firmware": 1,
    "models": 1,
    "sim": 2,
    "estimation": 2,
    "control": 2,
    "crtp": 2,
    "wire": 2,
    "analysis": 2,
    "scenario": 3,
    "hardware": 3,
    "pose_sources": 4,
    "flight": 5,
    "envs": 6,
    "serve": 6,
    "sweep": 6,
    "viz": 6,
    "report": 7,
    "commands": 8,
}
ROOT = (9, "nanoflie")  # the package root and ``python -m nanoflie``: above the commands
DATA_PACKAGES = ("scenarios",)  # YAML and JSON only: no code to rank


def layer_of(module: str) -> tuple[int, str]:
    parts = module.split(".")
    if len(parts) == 1 or parts[1] == "__main__":
        return ROOT
    name = parts[1]
    if name in DATA_PACKAGES:
        return 0, name
    if name not in RANKS:
        raise AssertionError(f"{module}: package {name!r} has no rank in the layer contract")
    return RANKS[name], name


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
        imported="nanoflie.flight.sim",
        line_number=1,
        line_contents="from nanoflie.flight.sim import fly",
    )
    graph.add_import(
        importer="nanoflie.control.position",
        imported="nanoflie.sim.world",
        line_number=2,
        line_contents="import nanoflie.sim.world",
    )
    graph.add_import(
        importer="nanoflie.firmware.pid",
        imported="nanoflie.sim.world",
        line_number=3,
        line_contents="import nanoflie.sim.world",
    )
    bad = forbidden_imports(graph)
    assert any(
        b.startswith("nanoflie.sim.world (sim) imports nanoflie.flight.sim (flight)") for b in bad
    )
    assert any("nanoflie.control.position (control) imports nanoflie.sim.world" in b for b in bad)
    assert any("nanoflie.firmware.pid (firmware) imports nanoflie.sim.world" in b for b in bad)
    assert package_circles(graph)


def package_circles(graph) -> list[tuple[str, str]]:
    """Pairs of top packages that each import the other, directly or through others."""
    tops = sorted({m.split(".")[1] for m in graph.modules if m.count(".") >= 1})
    found = []
    for i, a in enumerate(tops):
        for b in tops[i + 1 :]:
            pa, pb = f"nanoflie.{a}", f"nanoflie.{b}"
            if graph.chain_exists(
                importer=pa, imported=pb, as_packages=True
            ) and graph.chain_exists(importer=pb, imported=pa, as_packages=True):
                found.append((a, b))
    return found


def module_circles(graph) -> list[str]:
    """Modules that reach themselves through their own imports."""
    out = []
    for m in sorted(graph.modules):
        for d in graph.find_modules_directly_imported_by(m):
            if graph.chain_exists(importer=d, imported=m):
                out.append(f"{m} -> {d}")
    return out


def test_no_package_imports_another_that_imports_it(graph):
    assert package_circles(graph) == []


def test_no_module_import_circle(graph):
    assert module_circles(graph) == []
