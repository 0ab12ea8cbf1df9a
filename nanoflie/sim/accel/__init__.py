"""The vector env's optional accelerator backend: its free-flight substeps in JAX.

``physics="jax"`` runs what :func:`~nanoflie.envs.vector_step.substeps` runs for rows in free
flight (the uplink's arrivals, the commander, the 500 Hz firmware tick, the 100 Hz airframe
tick, the free-flight rigid-body step) as one ``jax.jit`` call per control period, the rows
under ``jax.vmap`` and the substeps under ``jax.lax.scan``. JAX puts it on a GPU where one is
installed (``pip install "jax[cuda12]"``) and on the CPU otherwise. Rows near anything they
could touch stop there, as they do on the CPU path, and MuJoCo steps them on the host.

The arithmetic is that of the numba kernels, operation for operation, in float64
(``jax.enable_x64`` around every trace and call, so the process's own JAX default is left
alone). XLA's transcendental functions are not libm's, so the results agree to rounding, not
bit for bit; ``tests/sim/test_accel_*.py`` and ``tests/envs/test_vector_env_jax.py``
measure how far.

JAX is an optional extra (``pip install nanoflie[accel]``); nothing else imports this package.
"""

from __future__ import annotations

import importlib.util


def available() -> bool:
    """Whether JAX can be imported."""
    return importlib.util.find_spec("jax") is not None


def require_jax():
    """The ``jax`` module, or a clear error saying how to install it."""
    if not available():
        raise ImportError(
            'physics="jax" needs JAX: pip install "nanoflie[accel]" '
            '(for a GPU: pip install "jax[cuda12]")'
        )
    import jax

    return jax


def x64():
    """The context every trace and call of this package runs in: float64 and int64 arrays."""
    return require_jax().enable_x64(True)
