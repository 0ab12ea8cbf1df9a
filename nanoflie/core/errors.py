"""Typed exceptions whose messages say what to fix."""

from __future__ import annotations


class NanoflieError(Exception):
    """Base class for every error nanoflie raises on purpose."""


class ScenarioError(NanoflieError):
    """A scenario, sweep or camera file is malformed.

    The message names the file, the key path and what is allowed.
    """

    def __init__(self, message: str, *, file: str | None = None, key: str | None = None):
        self.file = file
        self.key = key
        where = []
        if file:
            where.append(str(file))
        if key:
            where.append(f"key '{key}'")
        prefix = ": ".join(where)
        super().__init__(f"{prefix}: {message}" if prefix else message)


class LinkError(NanoflieError):
    """The link to a vehicle (radio, UDP or simulated) was lost or refused."""


class FrameError(NanoflieError):
    """A camera or depth frame is unusable (wrong shape, dtype or corrupt)."""
