"""The lab's judgement of a world state: the world protocol's ``Verdict`` (success, measured quantities, reason)."""

from __future__ import annotations

from simpact.worlds.protocol import Verdict

__all__ = ["Verdict"]
