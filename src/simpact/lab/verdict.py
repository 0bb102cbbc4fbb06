"""The lab's judgement of a world state: success, the measured quantities behind it, a one-line reason."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field


@dataclass(frozen=True)
class Verdict:
    success: bool
    reason: str
    metrics: Mapping[str, float] = field(default_factory=dict)

    def to_json(self) -> dict:
        return {"success": self.success, "reason": self.reason, "metrics": {k: _num(v) for k, v in self.metrics.items()}}


def _num(v):
    if isinstance(v, bool):
        return v
    try:
        return round(float(v), 5)
    except (TypeError, ValueError):
        return v
