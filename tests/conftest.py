"""Shared test set-up: import nanoflie first so MuJoCo picks EGL on a machine without a display."""

import nanoflie  # noqa: F401
