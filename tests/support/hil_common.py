"""Shared pieces of the hardware-in-the-loop contract tests: the short mission and free ports."""

from __future__ import annotations

import contextlib
import os
import socket
import threading
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

SHORT_HOVER = [
    "mission.takeoff.ramp_s=1.5",
    "mission.takeoff.settle_s=1.5",
    "mission.segments=[{goal: [0.0, 0.0, 1.0], duration_s: 2.0, record: hover}]",
]
THESIS_MOCAP_RMSE_CM = 7.0  # Table 7.5, MoCap row


def free_base_port(
    count: int = 1,
    streams: tuple[str, ...] = ("mocap", "truth"),
    kinds: tuple[int, ...] = (socket.SOCK_DGRAM,),
) -> int:
    """A CRTP port p with p .. p + count - 1 and their ``streams`` ports free on loopback.

    The side-stream ports follow :data:`nanoflie.wire.side_streams.PORT_OFFSETS`; each port is
    tried with every socket type in ``kinds`` (UDP only, unless a stream is TCP).
    """
    from nanoflie.wire.side_streams import PORT_OFFSETS

    offsets = (0, *(PORT_OFFSETS[name] for name in streams))
    rng = np.random.default_rng(os.getpid() + 31 * count + len(streams))
    for _ in range(50):
        p = int(rng.integers(20000, 40000))
        socks = []
        try:
            for q in (p + i + off for i in range(count) for off in offsets):
                for kind in kinds:
                    s = socket.socket(socket.AF_INET, kind)
                    socks.append(s)
                    s.bind(("127.0.0.1", q))
            return p
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free port range on loopback")


def free_port_triple() -> int:
    """A port p with p and its mocap and truth ports free on loopback (CRTP, mocap, truth)."""
    return free_base_port()


def client_env(home: str) -> dict[str, str]:
    return dict(os.environ, HOME=home)


@contextlib.contextmanager
def served(sc, port: int | None = None):
    """A :class:`SimServer` (what ``nanoflie serve`` runs) for ``sc`` stepping in a thread.

    ``server.stop_event`` stops its loop early (a peer that goes away without a word).
    """
    from nanoflie.serve.server import SimServer

    srv = SimServer(sc, port=free_port_triple() if port is None else port).start()
    stop = threading.Event()
    thread = threading.Thread(target=srv.run, args=(stop,), daemon=True)
    thread.start()
    srv.stop_event = stop
    try:
        yield srv
    finally:
        stop.set()
        thread.join(2.0)
        srv.close()


def within(timeout_s: float, fn: Callable[..., Any], *args: Any) -> Any:
    """Run ``fn(*args)`` in a thread (cflib has no UDP timeouts); fail the test if it hangs."""
    box: dict[str, Any] = {}

    def target() -> None:
        try:
            box["value"] = fn(*args)
        except BaseException as exc:  # re-raised in the test thread
            box["error"] = exc

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(timeout_s)
    if thread.is_alive():
        pytest.fail(f"{getattr(fn, '__name__', fn)} did not return within {timeout_s} s")
    if "error" in box:
        raise box["error"]
    return box.get("value")
