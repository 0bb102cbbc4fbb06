"""The registry of worlds: ``make("NAME:TASK", seed=...)`` builds a fresh world of a registered kind.

Built-in worlds and third-party ones register the same way: an entry point in the ``simpact.worlds`` group,
``name = "package.module:factory"``, where ``factory(task, seed=0, **options)`` returns a
:class:`~simpact.worlds.protocol.World`, and optionally ``factory.tasks()`` lists its task names. Entry points are
imported only when their name is asked for, so a world whose package is missing (a benchmark not installed)
breaks only its own name, with the install command in its message. ``register(name, factory)`` adds one at run
time (tests, notebooks).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from importlib import metadata
from typing import Any

from simpact.errors import ConfigError, RegistryError, SimpactError
from simpact.worlds.protocol import World

ENTRY_POINT_GROUP = "simpact.worlds"
DEFAULT_WORLD = "lab"

Factory = Callable[..., World]

_factories: dict[str, Factory] = {}
_entry_points: dict[str, metadata.EntryPoint] = {}
_lock = threading.RLock()
_discovered = False


def _discover() -> None:
    global _discovered
    with _lock:
        if not _discovered:
            _discovered = True
            for ep in metadata.entry_points(group=ENTRY_POINT_GROUP):
                _entry_points.setdefault(ep.name, ep)


def register(name: str, factory: Factory) -> None:
    """Register ``factory`` under ``name``; a taken name is an error."""
    if not name or ":" in name or not callable(factory):
        raise ConfigError(f"a world name must be non-empty without ':' and the factory callable, got {name!r}")
    _discover()
    with _lock:
        if name in _factories or name in _entry_points:
            raise RegistryError(f"world {name!r} is already registered; choose another name")
        _factories[name] = factory


def unregister(name: str) -> None:
    """Remove a world added with :func:`register` (tests). Entry points cannot be removed."""
    with _lock:
        _factories.pop(name, None)


def names() -> list[str]:
    _discover()
    with _lock:
        return sorted(set(_factories) | set(_entry_points))


def factory(name: str) -> Factory:
    _discover()
    with _lock:
        if name in _factories:
            return _factories[name]
        ep = _entry_points.get(name)
        if ep is None:
            raise RegistryError(f"unknown world {name!r}; valid worlds: {', '.join(names())}")
        try:
            f = ep.load()
        except ImportError as exc:
            raise RegistryError(
                f"world {name!r} could not be loaded from {ep.value} ({exc}); install its extra, "
                f"e.g. pip install 'simpact[{name}]'"
            ) from exc
        _factories[name] = f
        return f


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
