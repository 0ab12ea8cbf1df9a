"""Compiled kernels for the onboard firmware's 500 Hz hot path.

The firmware arithmetic (IMU noise, Mahony fusion, the PID cascade, the mixer and the thrust
curve) is written once, as small functions on floats and float64 arrays. :func:`njit` compiles
them with numba when it is installed; without numba, or with ``NUMBA_DISABLE_JIT=1``, the same
functions run as plain Python with the same results, only slower. The Python classes
(:class:`~nanoflie.firmware.mahony.MahonyFilter`,
:class:`~nanoflie.firmware.stabilizer.AttitudeRateController`, ...) keep their state in arrays
and call these kernels, so the readable API and the compiled loop cannot drift apart.

numba compiles without ``fastmath``: no reassociation and no fused multiply-add, so a kernel
gives the same bits compiled or interpreted.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

F = TypeVar("F", bound=Callable)

try:  # pragma: no cover - exercised by whichever environment runs the suite
    import numba as _numba
except ImportError:  # pragma: no cover
    _numba = None

ENABLED = _numba is not None and not _numba.config.DISABLE_JIT
#: Threads a parallel kernel may use (1 without numba).
THREADS = int(_numba.config.NUMBA_NUM_THREADS) if ENABLED else 1
#: ``numba.prange`` (a parallel loop in :func:`njit_parallel` kernels, a plain one elsewhere).
prange = _numba.prange if _numba is not None else range


def njit(fn: F) -> F:
    """Compile ``fn`` in nopython mode (cached on disk), or return it unchanged."""
    if _numba is None:
        return fn
    return _numba.njit(cache=True)(fn)


def njit_parallel(fn: F) -> F:
    """:func:`njit` with numba's parallel loops: the ``prange`` loops of ``fn`` run on
    :data:`THREADS` threads. Only for loops whose iterations share nothing they write."""
    if _numba is None:
        return fn
    return _numba.njit(cache=True, parallel=True)(fn)


def array_property(array_attr: str, index: int, doc: str | None = None) -> property:
    """A float attribute stored at ``getattr(obj, array_attr)[index]`` (a kernel's state)."""

    def get(obj) -> float:
        return float(getattr(obj, array_attr)[index])

    def set(obj, value: float) -> None:
        getattr(obj, array_attr)[index] = value

    return property(get, set, doc=doc)


def direct_entry(fn: Callable) -> Callable:
    """``fn``'s compiled entry point, once it has exactly one compiled signature; else ``fn``.

    Calling the entry point skips numba's dispatch (the type lookup of every argument: about
    60 ns per array, a third of the call for a kernel of thirty arrays). It converts the
    arguments as the compiled signature says without checking them, so use it only where every
    call passes the same kinds of argument (the same dtypes, dimensions and layouts) as the
    first, dispatched, call did.
    """
    sigs = getattr(fn, "signatures", None)
    if not ENABLED or sigs is None or len(sigs) != 1:
        return fn
    return fn.overloads[sigs[0]].entry_point
