"""Fixtures of the hardware-in-the-loop contract tests (``test_hil*.py``)."""

from __future__ import annotations

import pytest
from hil_common import served

from nanoflie.scenario import load_scenario


@pytest.fixture(scope="module")
def server():
    """One served vehicle for the module (the link-loss test stops it last)."""
    with served(load_scenario("hover_mocap")) as srv:
        yield srv


@pytest.fixture(scope="module")
def home(tmp_path_factory) -> str:
    return str(tmp_path_factory.mktemp("home"))  # a fresh cflib TOC cache, shared
