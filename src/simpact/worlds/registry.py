"""The registry of worlds: ``make("NAME:TASK", seed=...)`` builds a fresh world of a registered kind.

Built-in worlds and third-party ones register the same way: an entry point in the ``simpact.worlds`` group,
``name = "package.module:factory"``, where ``factory(task, seed=0, **options)`` returns a
:class:`~simpact.worlds.protocol.World`, and optionally ``factory.tasks()`` lists its task names. Entry points are
imported only when their name is asked for, so a world whose package is missing (a benchmark not installed)
breaks only its own name, with the install command in its message. ``register(name, factory)`` adds one at run
time (tests, notebooks).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from simpact.core.registry import Registry, did_you_mean
from simpact.errors import ConfigError, RegistryError, SimpactError
from simpact.worlds.protocol import World

ENTRY_POINT_GROUP = "simpact.worlds"
DEFAULT_WORLD = "lab"

Factory = Callable[..., World]


def _install_hint(name: str) -> str:
    from simpact.worlds.bridge import venvs

    if name in venvs.ENVS:
        return f"install it with: simpact worlds install {name}"
    return f"install its extra, e.g. pip install 'simpact[{name}]'"


WORLDS: Registry[Factory] = Registry("world", group=ENTRY_POINT_GROUP, install_hint=_install_hint)


def register(name: str, factory: Factory, description: str = "") -> None:
    """Register ``factory`` under ``name``; a taken name is an error."""
    WORLDS.register(name, factory, description=description)


def unregister(name: str) -> None:
    """Remove a world added with :func:`register` (tests). Entry points cannot be removed."""
    WORLDS.unregister(name)


def names() -> list[str]:
    """Every registered world name; imports none of them."""
    return WORLDS.names()


def factory(name: str) -> Factory:
    """The factory of world ``name`` (its module imported on first use; builds no world)."""
    return WORLDS.get(name)


def parse_spec(spec: str) -> tuple[str, str]:
    """``"NAME:TASK"`` -> ``(name, task)``; a bare ``"TASK"`` means the default world (the lab)."""
    if not isinstance(spec, str) or not spec.strip():
        raise ConfigError(f"a world is 'NAME:TASK' (e.g. lab:non_toppling_push), got {spec!r}")
    name, sep, task = spec.strip().partition(":")
    if not sep:
        return DEFAULT_WORLD, name
    if not task:
        raise ConfigError(f"world {spec!r} names no task: use NAME:TASK; tasks: {', '.join(tasks(name)) or '?'}")
    return name, task


def tasks(name: str) -> list[str]:
    """The task names a world offers, where its factory lists them."""
    f = factory(name)
    lister = getattr(f, "tasks", None)
    return list(lister()) if callable(lister) else []


def make(spec: str, seed: int = 0, **options: Any) -> World:
    """A fresh world for ``spec`` ("NAME:TASK", or "TASK" for the lab)."""
    name, task = parse_spec(spec)
    f = factory(name)
    known = tasks(name)  # an empty list: any task (the Franka takes an instruction)
    if known and task not in known:
        raise RegistryError(f"unknown {name} task {task!r}{did_you_mean(task, known)}; tasks: {', '.join(known)}")
    try:
        world = f(task, seed=seed, **options)
    except SimpactError:
        raise
    except TypeError as exc:
        raise ConfigError(f"invalid options for world {name!r}: {exc}") from exc
    if not isinstance(world, World):
        raise RegistryError(
            f"the factory for world {name!r} returned {type(world).__name__}, which lacks "
            "observe/execute/close (see docs/worlds.md)"
        )
    return world
