"""Shared test set-up: import nanoflie first so MuJoCo picks EGL on a machine without a display.

Property-based tests draw fixed examples in the suite (derandomised, so a run can't fail on
a draw the previous one never made); ``NANOFLIE_FUZZ_EXAMPLES=N`` turns the hunt for new
ones on.
"""

import os

from hypothesis import settings

import nanoflie  # noqa: F401

settings.register_profile("suite", derandomize=True, print_blob=True)
settings.register_profile("hunt", derandomize=False, print_blob=True)
settings.load_profile("hunt" if "NANOFLIE_FUZZ_EXAMPLES" in os.environ else "suite")


def pytest_collection_modifyitems(session, config, items):
    """The tests of the JAX backend run last, so that no test forks after JAX has started its
    threads (see ``tests/support/deferred_import.py``); the others keep their order."""
    items.sort(key=lambda item: "accel" in item.nodeid or "_jax" in item.nodeid)
