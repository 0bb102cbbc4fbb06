"""Explicit registry of lab task worlds: ``register`` raises on duplicates, ``make`` builds a fresh world."""

from __future__ import annotations

from collections.abc import Callable

from simpact.errors import RegistryError

_TASKS: dict[str, Callable[..., object]] = {}
_BUILTINS_LOADED = False


def register(name: str, factory: Callable[..., object]) -> None:
    if name in _TASKS:
        raise RegistryError(f"lab task '{name}' is already registered")
    _TASKS[name] = factory


def _load_builtins() -> None:
    global _BUILTINS_LOADED
    if not _BUILTINS_LOADED:
        _BUILTINS_LOADED = True
        import simpact.lab.tasks  # noqa: F401  (registers the seven tasks)


def names() -> list[str]:
    _load_builtins()
    return sorted(_TASKS)


def make(name: str, seed: int = 0, **options):
    """A fresh ground-truth world of task ``name`` randomized by ``seed`` (0-99 development, others evaluation)."""
    _load_builtins()
    if name not in _TASKS:
        raise RegistryError(f"unknown lab task '{name}'; valid tasks: {', '.join(sorted(_TASKS))}")
    return _TASKS[name](seed=seed, **options)
