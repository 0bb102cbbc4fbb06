"""The registry of VLM backend factories (a ``simpact.core.registry.Registry``).

Built-in backends and third-party ones register the same way: an entry point in the ``simpact.vlm_backends``
group, ``name = "package.module:Factory"``, where ``Factory(model=..., **options)`` returns a ``VLMBackend``,
imported only when its name is requested; ``register(name, factory)`` adds one at run time (tests, notebooks).

The default backend is always ``offline`` (a deterministic stand-in, not a VLM); a real model is used only
when the user asks for it with ``--vlm NAME[:MODEL]``, even if an API key happens to be set.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from simpact.core.registry import Registry
from simpact.errors import ConfigError, RegistryError, SimpactError
from simpact.vlm.protocol import VLMBackend

ENTRY_POINT_GROUP = "simpact.vlm_backends"
DEFAULT_BACKEND = "offline"
_EXTRAS = {"gemini": "gemini", "openai": "openai", "anthropic": "anthropic"}

Factory = Callable[..., VLMBackend]


def _install_hint(name: str) -> str:
    extra = _EXTRAS.get(name)
    return f"install its SDK with pip install 'simpact[{extra}]'" if extra else ""


BACKENDS: Registry[Factory] = Registry("VLM backend", group=ENTRY_POINT_GROUP, install_hint=_install_hint)


def register(name: str, factory: Factory, description: str = "") -> None:
    """Register ``factory`` under ``name``; a name already taken (registered or an entry point) is an error."""
    BACKENDS.register(name, factory, description=description)


def unregister(name: str) -> None:
    """Remove a backend added with :func:`register` (tests). Entry points cannot be removed."""
    BACKENDS.unregister(name)


def names() -> list[str]:
    """Every registered backend name (including ones whose module would fail to import)."""
    return BACKENDS.names()


def parse_spec(spec: str) -> tuple[str, str]:
    """``"NAME"`` or ``"NAME:MODEL"`` -> ``(name, model)``; the model may itself contain ':' (Ollama tags)."""
    if not isinstance(spec, str) or not spec.strip():
        raise ConfigError(f"a VLM spec is 'NAME' or 'NAME:MODEL', got {spec!r}; valid names: {', '.join(names())}")
    name, _, model = spec.strip().partition(":")
    return name.strip(), model.strip()


def get(spec: str = DEFAULT_BACKEND, **options: Any) -> VLMBackend:
    """A fresh backend for ``spec`` ("NAME" or "NAME:MODEL"); ``options`` go to the backend's options model."""
    name, model = parse_spec(spec)
    factory = BACKENDS.get(name)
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
