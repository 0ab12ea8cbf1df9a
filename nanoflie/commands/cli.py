"""The ``nanoflie`` command line (the contract: docs/design.md, "Command line").

Exit codes: 0 the run completed, 2 invalid input (the message names the problem), 1 an
internal error.
"""

from __future__ import annotations

import argparse
import importlib
import json
import logging
import math
import sys
import traceback
from pathlib import Path

from nanoflie.core.errors import NanoflieError, ScenarioError

log = logging.getLogger("nanoflie")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # argparse's own errors exit 2 with our prefix
        self.print_usage(sys.stderr)
        self.exit(2, f"nanoflie: error: {message}\n")


# Subcommands that live in their own modules. Each module is cheap to import and defines
# ``add_arguments(parser)`` and ``run(args) -> int``; a missing module reads "not available".
COMMAND_MODULES: dict[str, tuple[str, str]] = {
    "sweep": ("nanoflie.sweep.runner", "run a grid of scenario overrides x seeds"),
    "regress": (
        "nanoflie.commands.regress",
        "compare short seeded runs with scenarios/baselines.json",
    ),
    "record": ("nanoflie.commands.record", "record a EuRoC-layout dataset from a simulated flight"),
    "slam": ("nanoflie.commands.slam", "run the VI-SLAM on a EuRoC-layout folder"),
    "report": ("nanoflie.report.page", "write an HTML report from run folders"),
    "snapshot": ("nanoflie.commands.snapshot", "write PNGs of the simulated sensors"),
    "export-model": (
        "nanoflie.commands.export_model",
        "write a vehicle or a room as a standalone MJCF",
    ),
}


def build_parser(chosen: str | None = None) -> argparse.ArgumentParser:
    """The whole command line; a module command's arguments are loaded from its module only
    for ``chosen`` (the command being run), or for all of them when ``chosen`` is None."""
    p = _Parser(
        prog="nanoflie",
        description="Simulation-first testbed for visual-inertial flight of a Crazyflie.",
    )
    p.add_argument("-v", "--verbose", action="store_true", help="log the loaded options")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    _add_fly(sub)
    _add_bench(sub)
    sub.add_parser("list", help="list the bundled scenarios")
    s = sub.add_parser(
        "serve",
        help="serve a simulated Crazyflie over CRTP/UDP for cflib",
        description="Serve SCENARIO's simulated Crazyflie on udp://HOST:PORT in real time "
        "(options: --host 127.0.0.1 --port 19850 --mocap-port --duration --seed --set --fast).",
    )
    s.add_argument("args", nargs=argparse.REMAINDER, help="SCENARIO [--host H] [--port P] ...")
    _add_module_commands(sub, chosen)
    return p


def _add_fly(sub) -> None:
    f = sub.add_parser("fly", help="fly one scenario and write metrics, trajectories and figures")
    f.add_argument("scenario", help="a scenario name (see `nanoflie list`) or a YAML path")
    f.add_argument("--seed", type=int, default=None, help="random seed (default: the scenario's)")
    f.add_argument(
        "--out", type=Path, default=None, help="output folder (default runs/<scenario>-<seed>/)"
    )
    f.add_argument("--duration", type=float, default=None, help="stop after S seconds of sim time")
    f.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY.PATH=VALUE",
        help="override a scenario value, e.g. --set pose_source.mocap.lag_s=0.05",
    )
    f.add_argument(
        "--vehicle",
        default=None,
        metavar="URI",
        help="fly a real or served Crazyflie (radio://, udp://) instead of the in-process sim",
    )
    f.add_argument(
        "--rerun", type=Path, default=None, metavar="FILE", help="save a rerun recording (.rrd)"
    )
    f.add_argument("--rerun-spawn", action="store_true", help="stream to a live rerun viewer")
    f.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    f.add_argument(
        "--force",
        action="store_true",
        help="write into --out even when it holds files of another run (overwriting them)",
    )
    f.add_argument("--quiet", action="store_true", help="no progress bar or table")


def _add_bench(sub) -> None:
    b = sub.add_parser("bench", help="benchmarks, written as JSON")
    b.add_argument(
        "which",
        nargs="?",
        default="all",
        choices=["physics", "camera", "kinect", "vislam", "env", "all"],
    )
    b.add_argument("--json", type=Path, default=None, metavar="FILE", help="write the figures here")
    b.add_argument(
        "--seconds", type=float, default=20.0, help="sim seconds for the physics benchmark"
    )
    b.add_argument(
        "--num-envs",
        default=None,
        metavar="N[,N...]",
        help="env benchmark: also the vector env at these batch sizes, e.g. 1,64,1024",
    )


def _add_module_commands(sub, chosen: str | None = None) -> None:
    """One subcommand per :data:`COMMAND_MODULES` entry, its arguments from the module: all of
    them, or (``chosen``) only the one being run, so running a command imports no other."""
    for name, (module, text) in COMMAND_MODULES.items():
        if chosen is not None and name != chosen:
            s = sub.add_parser(name, help=text, add_help=False)
            s.add_argument("args", nargs=argparse.REMAINDER)
            continue
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name is None or not module.startswith(exc.name):
                raise  # the module is there but one of its own imports is missing
            s = sub.add_parser(name, help=f"{text} (not available in this version)")
            s.add_argument("args", nargs="*")
            continue
        s = sub.add_parser(name, help=text, description=(mod.__doc__ or text).strip())
        mod.add_arguments(s)
        s.set_defaults(_run=mod.run)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    words = [a for a in argv if not a.startswith("-")]
    chosen = words[0] if words and words[0] in COMMAND_MODULES else "" if words else None
    parser = build_parser(chosen)
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING, format="%(name)s: %(message)s"
    )
    try:
        if args.command == "fly":
            return cmd_fly(args)
        if args.command == "bench":
            return cmd_bench(args)
        if args.command == "serve":
            from nanoflie.serve.server import main_serve

            return main_serve(args.args)
        if args.command == "list":
            from nanoflie.scenario import list_scenarios

            for name in list_scenarios():
                print(name)
            return 0
        run = getattr(args, "_run", None)
        if run is not None:
            return int(run(args))
        print(f"nanoflie {args.command}: not available in this version yet", file=sys.stderr)
        return 1
    except ScenarioError as exc:
        print(f"nanoflie: invalid input: {exc}", file=sys.stderr)
        return 2
    except NanoflieError as exc:
        print(f"nanoflie: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("nanoflie: interrupted", file=sys.stderr)
        return 130
    except Exception:  # an internal error: say so, with the traceback, exit 1
        traceback.print_exc()
        return 1


def cmd_fly(args) -> int:
    from nanoflie.core.config import check_out_dir
    from nanoflie.scenario import load_scenario

    check_seed(args.seed)
    check_duration(args.duration)
    sc = load_scenario(args.scenario, args.set)
    seed = sc.seed if args.seed is None else args.seed
    if args.verbose:
        from nanoflie.core.config import to_dict

        log.info("scenario options: %s", json.dumps(to_dict(sc)))
    out = args.out or Path("runs") / f"{sc.name}-{seed}"
    check_out_dir(out, force=args.force, same_run=lambda d: _is_run_of(d, sc.name, seed))
    if args.rerun is not None:
        check_out_dir(args.rerun.parent, force=True, flag="--rerun")
    from nanoflie.flight.outputs import estimator_failure, write_outputs
    from nanoflie.flight.sim import fly  # the heavy imports, once the input is known to be good

    total = sc.duration_s if args.duration is None else min(args.duration, sc.duration_s)
    observers = []
    if args.rerun is not None or args.rerun_spawn:
        rerun_observer = _optional_feature("nanoflie.viz", "rerun_observer", "--rerun")
        observers.append(rerun_observer(sc, seed, path=args.rerun, spawn=args.rerun_spawn))
    if args.vehicle is not None:
        fly_vehicle = _optional_feature("nanoflie.flight.hil", "fly_vehicle", "--vehicle")

        def fly(sc, seed, duration_s, progress=None, observers=()):  # noqa: F811
            return fly_vehicle(sc, args.vehicle, seed, duration_s, progress, observers)

    if args.quiet or total < 3.0:
        result = fly(sc, seed=seed, duration_s=args.duration, observers=observers)
    else:
        from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

        with Progress(
            TextColumn("[bold]{task.description}"),
            BarColumn(),
            TextColumn("{task.completed:.0f}/{task.total:.0f} s sim"),
            TimeRemainingColumn(),
            transient=True,
        ) as bar:
            task = bar.add_task(f"flying {sc.name} (seed {seed})", total=total)
            result = fly(
                sc,
                seed=seed,
                duration_s=args.duration,
                progress=lambda t, T: bar.update(task, completed=t, total=T),
                observers=observers,
            )
    metrics = write_outputs(result, out, with_figures=not args.no_figures)
    if not args.quiet:
        print_summary(metrics, out)
    failure = estimator_failure(metrics)
    if failure:  # on stderr too, and in metrics.json (estimator.status, stable)
        print(f"nanoflie: {failure}", file=sys.stderr)
    return 0


def _is_run_of(out: Path, scenario: str, seed: int) -> bool:
    from nanoflie.flight.outputs import is_run_of

    return is_run_of(out, scenario, seed)


def check_seed(seed: int | None, flag: str = "--seed") -> None:
    """A seed numpy accepts: a non-negative integer (None: the scenario's)."""
    if seed is not None and seed < 0:
        raise ScenarioError(f"must be a non-negative integer, got {seed}", key=flag)


def check_duration(duration: float | None, flag: str = "--duration") -> None:
    """A finite, positive number of seconds (None: the whole mission)."""
    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise ScenarioError(f"must be a finite number of seconds > 0, got {duration}", key=flag)


def check_num_envs(text: str | None, flag: str = "--num-envs") -> tuple[int, ...]:
    """A comma-separated list of batch sizes, each a whole number >= 1 (None: none)."""
    if text is None:
        return ()
    try:
        sizes = tuple(int(x) for x in text.split(","))
    except ValueError:
        sizes = ()
    if not sizes or any(n < 1 for n in sizes):
        raise ScenarioError(
            f"must be whole numbers >= 1 separated by commas, got {text!r}", key=flag
        )
    return sizes


def _optional_feature(module: str, attr: str, flag: str):
    try:
        return getattr(importlib.import_module(module), attr)
    except (ModuleNotFoundError, AttributeError) as exc:
        raise ScenarioError(f"{flag} is not available in this version ({exc})", key=flag) from exc


def print_summary(m: dict, out: Path) -> None:
    from rich.console import Console
    from rich.table import Table

    con = Console()
    t = Table(title=f"{m['scenario']} seed {m['seed']}: {'stable' if m['stable'] else 'UNSTABLE'}")
    t.add_column("metric")
    for col in ("x", "y", "z", "xyz"):
        t.add_column(col, justify="right")

    def fmt(v):
        return "-" if v is None else f"{v:.2f}"

    if "hover" in m:
        for key, label in (("rmse_cm", "hover RMSE [cm]"), ("max_cm", "hover max [cm]")):
            t.add_row(label, *(fmt(m["hover"][key][a]) for a in ("x", "y", "z", "xyz")))
    con.print(t)
    if "waypoints" in m:
        w = Table(title="steps (thesis sec. 5.2.1)")
        w.add_column("metric")
        for col in ("xy", "z_up", "z_down"):
            w.add_column(col, justify="right")
        for key in ("rise_time_s", "overshoot_cm", "convergence_s"):
            w.add_row(key, *(fmt(m["waypoints"][key].get(c)) for c in ("xy", "z_up", "z_down")))
        con.print(w)
    if not m["stable"]:
        con.print(f"[red]{m.get('failure')}[/red]")
    con.print(f"real-time factor {m['realtime_factor']:.1f}x; results in {out}/")


def cmd_bench(args) -> int:
    from nanoflie.commands.bench import run_benchmarks

    check_duration(args.seconds, "--seconds")
    if args.json is not None:
        from nanoflie.core.config import check_out_dir

        if args.json.is_dir():
            raise ScenarioError(
                "is a folder; allowed: a file name", file=str(args.json), key="--json"
            )
        check_out_dir(args.json.parent, force=True, flag="--json")
    num_envs = check_num_envs(args.num_envs)
    results = run_benchmarks(args.which, physics_seconds=args.seconds, num_envs=num_envs)
    text = json.dumps(results, indent=2)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
