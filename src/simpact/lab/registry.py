"""Explicit registry of lab task worlds: ``register`` raises on duplicates, ``make`` builds a fresh world.

The built-in tasks (``simpact.lab.tasks.TASKS``) are registered once, on the registry's first use, through
``register`` like any third-party task; so a third-party name that clashes with a built-in one fails at once.
"""

from __future__ import annotations

from collections.abc import Callable

from simpact.errors import RegistryError

_TASKS: dict[str, Callable[..., object]] = {}
_BUILTINS_LOADED = False


def _load_builtins() -> None:
    global _BUILTINS_LOADED
    if _BUILTINS_LOADED:
        return
    _BUILTINS_LOADED = True  # before registering: register() calls back here
    from simpact.lab.tasks import TASKS  # the task worlds import MuJoCo: only when a task is first asked for

    for world in TASKS:
        register(world.name, world)


def register(name: str, factory: Callable[..., object]) -> None:
    """Add task ``name``, built by ``factory(seed=..., **options)``; a name already taken raises."""
    _load_builtins()
    if name in _TASKS:
        raise RegistryError(f"lab task '{name}' is already registered")
    _TASKS[name] = factory


def names() -> list[str]:
    _load_builtins()
    return sorted(_TASKS)


def make(name: str, seed: int = 0, **options):
    """A fresh ground-truth world of task ``name`` randomized by ``seed`` (0-99 development, others evaluation)."""
    _load_builtins()
    if name not in _TASKS:
        raise RegistryError(f"unknown lab task '{name}'; valid tasks: {', '.join(sorted(_TASKS))}")
    return _TASKS[name](seed=seed, **options)


def make_world(task: str, seed: int = 0, move: str | None = None, **options):
    """The lab as a world kind (``--world lab:TASK``, entry point ``simpact.worlds: lab``): task ``task`` at
    ``seed``, optionally seen in a moved world frame (``move="x,y,z[,yaw_deg]"``, see ``simpact.worlds.moved``)."""
    world = make(task, seed, **options)
    if move:
        from simpact.worlds.moved import MovedFrame, parse_move

        return MovedFrame(world, parse_move(move))
    return world


make_world.tasks = names  # type: ignore[attr-defined]
