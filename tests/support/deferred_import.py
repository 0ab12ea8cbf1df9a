"""A module imported on first use, not when pytest collects the test file.

JAX starts threads when it is imported, and a process that forks after that may deadlock (JAX
warns). pytest imports every test module before it runs the first test, and later tests fork
(Gymnasium's ``AsyncVectorEnv``, the sweep's workers), so the JAX tests import JAX only when
they run, and the root conftest runs them last.
"""

from __future__ import annotations

import importlib


class Deferred:
    """Attribute access on this imports module ``name`` then reads the attribute there."""

    def __init__(self, name: str):
        self._name = name

    def __getattr__(self, attr: str):
        if attr.startswith("_") or attr == "pytestmark":  # pytest's probes while collecting
            raise AttributeError(attr)
        return getattr(importlib.import_module(self._name), attr)
