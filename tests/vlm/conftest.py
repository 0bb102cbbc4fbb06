from __future__ import annotations

import pytest

from simpact.vlm import policy as policy_mod
from simpact.vlm.backends._common import KEY_ENV_VARS

from .fakeserver import FakeServer


@pytest.fixture
def server():
    s = FakeServer()
    yield s
    s.close()


@pytest.fixture
def sleeps(monkeypatch):
    """Record the policy's backoff delays instead of sleeping."""
    delays: list[float] = []
    monkeypatch.setattr(policy_mod, "_sleep", delays.append)
    return delays


@pytest.fixture(autouse=True)
def _clean_env(monkeypatch):
    for v in KEY_ENV_VARS:
        monkeypatch.delenv(v, raising=False)
    for b in ("GEMINI", "OPENAI", "ANTHROPIC"):
        monkeypatch.delenv(f"SIMPACT_{b}_MODEL", raising=False)
