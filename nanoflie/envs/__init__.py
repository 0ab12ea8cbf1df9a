"""Gymnasium environments (in progress)."""


def register_envs() -> None:
    """Nothing to register yet."""
