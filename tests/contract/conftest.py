"""Fixtures of the hardware-in-the-loop contract tests (``test_hil*.py``)."""

from __future__ import annotations

import threading

import pytest
from hil_common import free_port_triple

from nanoflie.scenario import load_scenario
from nanoflie.serve import SimServer


@pytest.fixture(scope="module")
def server():
    """One served vehicle for the module (the link-loss test stops it last)."""
    srv = SimServer(load_scenario("hover_mocap"), port=free_port_triple()).start()
    stop = threading.Event()
    thread = threading.Thread(target=srv.run, args=(stop,), daemon=True)
    thread.start()
    srv.stop_event = stop
    yield srv
    stop.set()
    thread.join(2.0)
    srv.close()


@pytest.fixture(scope="module")
def home(tmp_path_factory) -> str:
    return str(tmp_path_factory.mktemp("home"))  # a fresh cflib TOC cache, shared
