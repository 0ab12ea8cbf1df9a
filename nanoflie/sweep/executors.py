"""Run sweep cells (``scenario, seed, duration_s``) here, on a process pool or on Ray.

Each cell is a pure function of its job, so the three executors give the same numbers; results
come in completion order. Pool workers die with the sweep: a ``kill -9`` of the parent would
otherwise leave them blocked forever on the pool's call queue (see :func:`die_with_parent`).
"""

from __future__ import annotations

import os
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from typing import Any

from nanoflie.core.errors import ScenarioError

__all__ = ["die_with_parent", "execute", "ray_connect", "run_cell"]

_PR_SET_PDEATHSIG = 1  # linux/prctl.h
_PARENT_POLL_S = 0.5


def die_with_parent(parent_pid: int) -> None:
    """Make this process exit when ``parent_pid`` (the process that started it) dies.

    A pool worker's initializer. On Linux the kernel sends SIGKILL at the parent's death
    (``prctl(PR_SET_PDEATHSIG)``); everywhere, a daemon thread also checks every 0.5 s that the
    parent is still ours (an orphan is re-parented, so ``getppid`` changes) and exits if not.
    """
    if sys.platform.startswith("linux"):
        import ctypes
        import signal

        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):
            pass  # the polling thread below still covers it
    if os.getppid() != parent_pid:  # the parent died before we got here
        os._exit(1)

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(_PARENT_POLL_S)
        os._exit(1)

    threading.Thread(target=watch, name="nanoflie-parent-watch", daemon=True).start()


def run_cell(scenario: Any, seed: int, duration_s: float | None) -> dict:
    """Fly one cell and return its metrics (without the wall-clock real-time factor)."""
    from nanoflie.flight.outputs import compute_metrics
    from nanoflie.flight.sim import fly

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
    with ProcessPoolExecutor(
        max_workers=workers, mp_context=ctx, initializer=die_with_parent, initargs=(os.getpid(),)
    ) as pool:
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
