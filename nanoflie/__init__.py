"""nanoflie: a simulation-first testbed for visual-inertial flight of nano-quadrotors.

The import package maps the project's top-level folders: ``nanoflie.sim`` is ``sim/``,
``nanoflie.estimation`` is ``estimation/`` and so on (see ``pyproject.toml``).
"""

from __future__ import annotations

import os

# Offscreen rendering on a machine without a display goes through EGL (Mesa on the CPU).
if not os.environ.get("DISPLAY") and not os.environ.get("MUJOCO_GL"):
    os.environ["MUJOCO_GL"] = "egl"
if os.environ.get("MUJOCO_GL") == "egl":
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

__version__ = "0.1.0"


def _register_envs() -> None:
    # ``import nanoflie`` makes gymnasium.make("nanoflie/Hover-v0") work (gymnasium 1.x does not
    # run the ``gymnasium.envs`` entry point by itself). The env modules load only on make().
    try:
        from nanoflie.envs import register_envs
    except ImportError:  # gymnasium missing: the rest of nanoflie works without it
        return
    register_envs()


_register_envs()
