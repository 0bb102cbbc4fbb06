"""One registry for every kind of plug-in: VLM backends, worlds, lab tasks and planner variants.

A registry holds descriptors (``Entry``: a name, what it is, the tasks it offers), so listing builds nothing. A
factory comes from ``register`` (built-ins, tests, notebooks) or from an entry point in the registry's group
(``name = "package.module:factory"``), imported only when its name is first asked for: a plug-in whose module
fails to import (a missing extra, a bug) breaks only its own name, and the error, cached, names the install
hint. A name taken twice (registered twice, or claimed by two installed packages) is refused; an unknown name
lists the valid ones and suggests the closest.
"""

from __future__ import annotations

import difflib
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from importlib import metadata
from typing import Any, Generic, TypeVar

from simpact.errors import ConfigError, RegistryError

F = TypeVar("F")


@dataclass(frozen=True)
class Entry(Generic[F]):
    """A registered name: its factory (None until an entry point is loaded), the entry point's ``module:attr``,
    a one-line description and the tasks it offers (worlds)."""

    name: str
    factory: F | None = None
    target: str = ""
    description: str = ""
    tasks: tuple[str, ...] = ()
    info: Mapping[str, Any] = field(default_factory=dict)


def did_you_mean(name: str, valid: list[str]) -> str:
    """``" (did you mean 'x'?)"`` for the closest valid name, or ``""``."""
    close = difflib.get_close_matches(name, valid, n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


class Registry(Generic[F]):
    """Named factories of one ``kind`` (e.g. "VLM backend"), from ``register`` and the entry-point ``group``.

    ``builtins(registry)``, if given, registers the built-in entries on first use (so a third party's clash with a
    built-in name fails at once). ``install_hint(name)`` words the fix when an entry point fails to load;
    ``accepts(factory)`` says what may be registered (default: any callable)."""

    def __init__(
        self,
        kind: str,
        *,
        group: str | None = None,
        builtins: Callable[[Registry[F]], None] | None = None,
        install_hint: Callable[[str], str] | None = None,
        accepts: Callable[[Any], bool] = callable,
    ):
        self.kind, self.group, self._accepts = kind, group, accepts
        self._builtins = builtins
        self._hint = install_hint or (lambda name: "")
        self._entries: dict[str, Entry[F]] = {}
        self._errors: dict[str, str] = {}
        self._ready = False
        self._lock = threading.RLock()

    # --- filling ---------------------------------------------------------------------------------------------
    def _discover(self) -> None:
        with self._lock:
            if self._ready:
                return
            self._ready = True  # before the built-ins: their register() calls come back here
            if self._builtins is not None:
                self._builtins(self)
            if self.group is None:
                return
            for ep in metadata.entry_points(group=self.group):
                known = self._entries.get(ep.name)
                if known is None:
                    self._entries[ep.name] = Entry(ep.name, target=ep.value)
                elif known.target != ep.value:  # two distributions claim one name: reported on use
                    self._errors[ep.name] = (
                        f"two installed packages register {self.kind} {ep.name!r} ({known.target or 'built in'} and "
                        f"{ep.value}); uninstall one"
                    )

    def register(
        self,
        name: str,
        factory: F,
        *,
        description: str = "",
        tasks: tuple[str, ...] = (),
        **info: Any,
    ) -> Entry[F]:
        """Add ``factory`` under ``name``; a name already taken (registered or an entry point) is an error."""
        if not name or ":" in name or not self._accepts(factory):
            raise ConfigError(
                f"a {self.kind} name must be non-empty without ':' and its factory callable, got {name!r}"
            )
        self._discover()
        with self._lock:
            if name in self._entries:
                raise RegistryError(f"{self.kind} {name!r} is already registered; choose another name")
            entry = Entry(name, factory, description=description, tasks=tuple(tasks), info=dict(info))
            self._entries[name] = entry
            return entry

    def unregister(self, name: str) -> None:
        """Remove an entry added with :meth:`register` (tests). Entry points cannot be removed."""
        with self._lock:
            e = self._entries.get(name)
            if e is not None and not e.target:
                del self._entries[name]

    # --- reading ---------------------------------------------------------------------------------------------
    def names(self) -> list[str]:
        """Every registered name, including ones whose module would fail to import. Imports nothing."""
        self._discover()
        with self._lock:
            return sorted(self._entries)

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and name in self.names()

    def entry(self, name: str) -> Entry[F]:
        """The descriptor of ``name`` without loading it; an unknown name lists the valid ones."""
        self._discover()
        with self._lock:
            if name in self._entries:
                return self._entries[name]
        valid = self.names()
        raise RegistryError(f"unknown {self.kind} {name!r}{did_you_mean(name, valid)}; valid: {', '.join(valid)}")

    def get(self, name: str) -> F:
        """The factory of ``name``, importing its entry point on first use (a failure is cached and reported)."""
        e = self.entry(name)
        with self._lock:
            if name in self._errors:
                raise RegistryError(self._errors[name])
            if e.factory is not None:
                return e.factory
            try:
                obj = metadata.EntryPoint(name, e.target, self.group or "").load()
            except Exception as exc:  # noqa: BLE001 - any failure to load disables only this one name
                hint = self._hint(name)
                others = ", ".join(n for n in self.names() if n != name)
                self._errors[name] = (
                    f"{self.kind} {name!r} could not be loaded from {e.target}: {type(exc).__name__}: {exc}"
                    + (f"; {hint}" if hint else "")
                    + (f". Others still work: {others}" if others else "")
                )
                raise RegistryError(self._errors[name]) from exc
            self._entries[name] = replace(e, factory=obj)
            return obj
