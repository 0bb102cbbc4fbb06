"""The registry of VLM backend factories.

Built-in backends and third-party ones register the same way: an entry point in the ``simpact.vlm_backends``
group, ``name = "package.module:Factory"``, where ``Factory(model=..., **options)`` returns a ``VLMBackend``.
Entry points are read lazily on the first lookup and imported only when their name is requested, so a
backend whose module fails to import (a missing SDK, a bug, a module not written yet) breaks only that name.
``register(name, factory)`` adds one at run time (tests, notebooks).

The default backend is always ``offline`` (a deterministic stand-in, not a VLM); a real model is used only
when the user asks for it with ``--vlm NAME[:MODEL]``, even if an API key happens to be set.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from importlib import metadata
from typing import Any

from simpact.errors import ConfigError, RegistryError, SimpactError
from simpact.vlm.protocol import VLMBackend

ENTRY_POINT_GROUP = "simpact.vlm_backends"
DEFAULT_BACKEND = "offline"

Factory = Callable[..., VLMBackend]

_factories: dict[str, Factory] = {}
_entry_points: dict[str, metadata.EntryPoint] = {}
_load_errors: dict[str, str] = {}
_discovered = False
_lock = threading.RLock()


def _discover() -> None:
    global _discovered
    with _lock:
        if _discovered:
            return
        _discovered = True
        for ep in metadata.entry_points(group=ENTRY_POINT_GROUP):
            # The first distribution to claim a name wins; a duplicate is recorded and reported on use.
            if ep.name in _entry_points and _entry_points[ep.name].value != ep.value:
                _load_errors[ep.name] = (
                    f"two installed packages register VLM backend {ep.name!r} "
                    f"({_entry_points[ep.name].value} and {ep.value}); uninstall one"
                )
                continue
            _entry_points.setdefault(ep.name, ep)


def register(name: str, factory: Factory) -> None:
    """Register ``factory`` under ``name``; a name already taken (registered or an entry point) is an error."""
    if not name or ":" in name or not callable(factory):
        raise ConfigError(f"a backend name must be non-empty without ':' and the factory callable, got {name!r}")
    _discover()
    with _lock:
        if name in _factories or name in _entry_points:
            raise RegistryError(f"VLM backend {name!r} is already registered; choose another name")
        _factories[name] = factory


def unregister(name: str) -> None:
    """Remove a backend added with :func:`register` (tests). Entry points cannot be removed."""
    with _lock:
        _factories.pop(name, None)


def names() -> list[str]:
    """Every registered backend name (including ones whose module would fail to import)."""
    _discover()
    with _lock:
        return sorted(set(_factories) | set(_entry_points))


def _factory(name: str) -> Factory:
    _discover()
    with _lock:
        if name in _factories:
            return _factories[name]
        if name in _load_errors:
            raise RegistryError(_load_errors[name])
        ep = _entry_points.get(name)
        if ep is None:
            raise RegistryError(f"unknown VLM backend {name!r}; valid backends: {', '.join(names())}")
        try:
            factory = ep.load()
        except Exception as exc:  # noqa: BLE001 - any import failure must only disable this one name
            _load_errors[name] = (
                f"VLM backend {name!r} could not be loaded from {ep.value}: {type(exc).__name__}: {exc}. "
                f"Other backends still work: {', '.join(n for n in names() if n != name)}"
            )
            raise RegistryError(_load_errors[name]) from exc
        _factories[name] = factory
        return factory


def parse_spec(spec: str) -> tuple[str, str]:
    """``"NAME"`` or ``"NAME:MODEL"`` -> ``(name, model)``; the model may itself contain ':' (Ollama tags)."""
    if not isinstance(spec, str) or not spec.strip():
        raise ConfigError(f"a VLM spec is 'NAME' or 'NAME:MODEL', got {spec!r}; valid names: {', '.join(names())}")
    name, _, model = spec.strip().partition(":")
    return name.strip(), model.strip()


def get(spec: str = DEFAULT_BACKEND, **options: Any) -> VLMBackend:
    """A fresh backend for ``spec`` ("NAME" or "NAME:MODEL"); ``options`` go to the backend's options model."""
    name, model = parse_spec(spec)
    factory = _factory(name)
    if model:
        if options.get("model") not in (None, "", model):
            raise ConfigError(f"the model is given twice ({model!r} in the spec, {options['model']!r} as option)")
        options["model"] = model
    try:
        backend = factory(**options)
    except SimpactError:
        raise
    except (TypeError, ValueError) as exc:  # pydantic's ValidationError is a ValueError
        raise ConfigError(f"invalid options for VLM backend {name!r}: {exc}") from exc
    if not isinstance(backend, VLMBackend):
        raise RegistryError(f"the factory for VLM backend {name!r} returned {type(backend).__name__}, not a VLMBackend")
    return backend


def default_backend(**options: Any) -> VLMBackend:
    """The ``offline`` backend, always (see the module docstring)."""
    return get(DEFAULT_BACKEND, **options)
