"""Optional hardware packages: import them lazily, and say how to install them when missing."""

from __future__ import annotations

import importlib
from types import ModuleType

from nanoflie.core.errors import LinkError


class MissingDependencyError(LinkError, ImportError):
    """An optional hardware package is not installed; the message is the install hint."""


def install_hint(package: str) -> str:
    return f"pip install nanoflie[hw] ({package})"


def require(module: str, package: str | None = None, what: str = "") -> ModuleType:
    """Import ``module`` or raise :class:`MissingDependencyError` with a one-line hint."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        purpose = f" for {what}" if what else ""
        raise MissingDependencyError(
            f"{module!r} is missing{purpose}: {install_hint(package or module)}"
        ) from exc
