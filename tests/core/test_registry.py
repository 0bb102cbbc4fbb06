"""The one registry every plug-in kind uses: descriptors listed without loading, duplicates refused, unknown names
answered with the valid ones and the closest, load errors cached with the install hint."""

from __future__ import annotations

import pytest

from simpact.core.registry import Entry, Registry
from simpact.errors import RegistryError


def test_listing_builds_nothing_and_describes_each_entry():
    """names() and entry() read descriptors; no factory is called."""
    calls = []
    r: Registry = Registry("widget")
    r.register("a", lambda: calls.append("a"), description="the first", tasks=("x", "y"))
    assert r.names() == ["a"] and r.entry("a").description == "the first" and r.entry("a").tasks == ("x", "y")
    assert calls == []


def test_builtins_are_registered_on_first_use_so_a_clash_fails_at_once():
    """A third-party name that collides with a built-in is refused at its registration."""
    r: Registry = Registry("widget", builtins=lambda reg: reg.register("core", lambda: 1))
    with pytest.raises(RegistryError, match="already registered"):
        r.register("core", lambda: 2)


def test_an_entry_point_that_fails_to_load_names_the_hint_and_is_not_retried():
    """The failure is cached, carries the install hint, and leaves the other names working."""
    r: Registry = Registry("widget", install_hint=lambda name: f"pip install 'simpact[{name}]'")
    r.register("ok", lambda: 1)
    r._entries["broken"] = Entry("broken", target="simpact_no_such_module:thing")
    with pytest.raises(RegistryError, match=r"ModuleNotFoundError.*pip install 'simpact\[broken\]'.*Others.*ok"):
        r.get("broken")
    with pytest.raises(RegistryError, match="could not be loaded"):
        r.get("broken")
    assert r.get("ok")() == 1


def test_an_unknown_name_lists_the_valid_ones_and_suggests_the_closest():
    """A typo gets a 'did you mean'; a name unlike any gets the list alone."""
    r: Registry = Registry("widget")
    for n in ("shape_rope", "shape_dough", "sweeping"):
        r.register(n, lambda: None)
    with pytest.raises(RegistryError, match=r"'shape_rop' \(did you mean 'shape_rope'\?\); valid: shape_dough"):
        r.get("shape_rop")
    with pytest.raises(RegistryError) as e:
        r.get("zzz")
    assert "did you mean" not in str(e.value)


def test_all_four_kinds_are_registries():
    """VLM backends, worlds, lab tasks and planner variants are instances of the one Registry class."""
    from simpact.lab import registry as lab
    from simpact.planning import variants
    from simpact.vlm import registry as vlm
    from simpact.worlds import registry as worlds

    for reg in (vlm.BACKENDS, worlds.WORLDS, lab.TASKS, variants.VARIANTS):
        assert type(reg) is Registry and reg.names()
