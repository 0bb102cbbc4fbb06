"""The backend registry: entry-point discovery, specs, duplicates, unknown names, broken entry points."""

from __future__ import annotations

from importlib import metadata

import pytest

from simpact.core.registry import Entry, Registry
from simpact.errors import ConfigError, RegistryError
from simpact.vlm import registry
from simpact.vlm.backends.scripted import ScriptedBackend


@pytest.fixture
def isolated(monkeypatch):
    """The backend registry, fresh: run-time additions and entry-point edits vanish after the test."""
    fresh = Registry("VLM backend", group=registry.ENTRY_POINT_GROUP, install_hint=registry._install_hint)
    monkeypatch.setattr(registry, "BACKENDS", fresh)
    return registry


def test_builtin_backends_come_from_the_entry_point_group(isolated):
    """Every built-in name is discovered through the simpact.vlm_backends group."""
    eps = {ep.name for ep in metadata.entry_points(group=registry.ENTRY_POINT_GROUP)}
    assert {"offline", "scripted", "replay", "manual", "gemini", "openai", "anthropic"} <= eps
    assert eps <= set(isolated.names())


def test_get_returns_a_fresh_backend_and_the_spec_sets_the_model(isolated):
    """get('scripted:foo') builds a new instance each time with model 'foo'."""
    a, b = isolated.get("scripted:foo"), isolated.get("scripted:foo")
    assert isinstance(a, ScriptedBackend) and a is not b and a.model == "foo"


def test_a_model_with_colons_is_kept_whole():
    """Ollama tags such as 'llama3.2-vision:11b' survive the NAME:MODEL split."""
    assert registry.parse_spec("openai:llama3.2-vision:11b") == ("openai", "llama3.2-vision:11b")


def test_an_unknown_name_lists_the_valid_ones(isolated):
    """An unknown backend is a RegistryError listing the registered names."""
    with pytest.raises(RegistryError, match="valid: .*gemini.*openai") as ei:
        isolated.get("gpt5")
    assert "'gpt5'" in str(ei.value)
    with pytest.raises(RegistryError, match="did you mean 'gemini'"):
        isolated.get("gemni")


def test_registering_a_taken_name_is_an_error(isolated):
    """register raises on a duplicate, whether the name is a built-in entry point or a run-time addition."""
    with pytest.raises(RegistryError, match="already registered"):
        isolated.register("openai", ScriptedBackend)
    isolated.register("mine", lambda **kw: ScriptedBackend(["{}"], **kw))
    with pytest.raises(RegistryError, match="already registered"):
        isolated.register("mine", ScriptedBackend)
    assert isolated.get("mine:m1").model == "m1"


def test_a_broken_entry_point_fails_only_when_requested_and_names_the_problem(isolated):
    """An entry point whose module does not import is listed, errors on get naming the module, and spares others."""
    isolated.BACKENDS.names()  # discovered
    isolated.BACKENDS._entries["broken"] = Entry("broken", target="simpact_no_such_module:Backend")
    assert "broken" in isolated.names()
    with pytest.raises(RegistryError, match="simpact_no_such_module.*ModuleNotFoundError"):
        isolated.get("broken")
    with pytest.raises(RegistryError, match="could not be loaded"):  # remembered, not retried
        isolated.get("broken")
    assert isinstance(isolated.get("scripted"), ScriptedBackend)


def test_a_factory_that_returns_no_backend_is_rejected(isolated):
    """A factory returning something without complete/name/model is a RegistryError."""
    isolated.register("bogus", lambda **kw: object())
    with pytest.raises(RegistryError, match="not a VLMBackend"):
        isolated.get("bogus")


def test_the_default_backend_is_offline_even_with_an_api_key_set(isolated, monkeypatch):
    """default_backend() asks for 'offline' whatever keys the environment holds."""
    monkeypatch.setenv("OPENAI_API_KEY", "sk-test-should-not-matter")
    monkeypatch.setenv("GEMINI_API_KEY", "gm-test-should-not-matter")
    isolated.BACKENDS.names()
    isolated.BACKENDS._entries["offline"] = Entry("offline", lambda **kw: ScriptedBackend(model="offline-stand-in"))
    assert isolated.default_backend().model == "offline-stand-in"
    assert registry.DEFAULT_BACKEND == "offline"


def test_default_model_names_follow_the_environment(monkeypatch, isolated):
    """SIMPACT_GEMINI_MODEL overrides the built-in default model; without it the default is not the retired 2.5-pro."""
    monkeypatch.setenv("GEMINI_API_KEY", "gm-test-key-000000")
    assert isolated.get("gemini").model == "gemini-3.8-flash"
    monkeypatch.setenv("SIMPACT_GEMINI_MODEL", "gemini-3-pro")
    assert isolated.get("gemini").model == "gemini-3-pro"
    assert isolated.get("gemini:gemini-x").model == "gemini-x"


def test_an_empty_spec_is_a_config_error():
    """'' is not a spec."""
    with pytest.raises(ConfigError, match="NAME:MODEL"):
        registry.parse_spec("  ")


def test_import_simpact_vlm_imports_no_sdk():
    """Importing simpact and simpact.vlm (and building the registry) loads none of the SDKs."""
    import subprocess
    import sys

    code = (
        "import sys, simpact, simpact.vlm as v; v.names(); v.get('scripted');"
        "bad=[m for m in sys.modules if m.split('.')[0] in ('openai','anthropic','httpx','httpx2')"
        " or m.startswith('google.genai')];"
        "print(bad); sys.exit(1 if bad else 0)"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
