"""The registry of lab task worlds (a ``simpact.core.registry.Registry``): ``register`` raises on a duplicate,
``make`` builds a fresh world, and listing builds none (each entry describes its task by its instruction).

The built-in tasks (``simpact.lab.tasks.TASKS``) are registered on the registry's first use, through the same
``register`` a third party calls, so a third-party name that clashes with a built-in one fails at once.
"""

from __future__ import annotations

from collections.abc import Callable

from simpact.core.registry import Registry


def _builtins(registry: Registry) -> None:
    from simpact.lab.tasks import TASKS  # the task worlds import MuJoCo: only when the lab is first asked for

    for world in TASKS:
        registry.register(world.name, world, description=world.instruction)


TASKS: Registry[Callable[..., object]] = Registry("lab task", builtins=_builtins)


def register(name: str, factory: Callable[..., object], description: str = "") -> None:
    """Add task ``name``, built by ``factory(seed=..., **options)``; a name already taken raises."""
    TASKS.register(name, factory, description=description)


def names() -> list[str]:
    return TASKS.names()


def describe() -> dict[str, str]:
    """Each task's instruction (its entry's description), without building a world."""
    return {n: TASKS.entry(n).description for n in TASKS.names()}


def make(name: str, seed: int = 0, **options):
    """A fresh ground-truth world of task ``name`` randomized by ``seed`` (0-99 development, others evaluation)."""
    return TASKS.get(name)(seed=seed, **options)


def make_world(task: str, seed: int = 0, move: str | None = None, **options):
    """The lab as a world kind (``--world lab:TASK``, entry point ``simpact.worlds: lab``): task ``task`` at
    ``seed``, optionally seen in a moved world frame (``move="x,y,z[,yaw_deg]"``, see ``simpact.worlds.moved``)."""
    world = make(task, seed, **options)
    if move:
        from simpact.worlds.moved import MovedFrame, parse_move

        return MovedFrame(world, parse_move(move))
    return world


make_world.tasks = names  # type: ignore[attr-defined]
