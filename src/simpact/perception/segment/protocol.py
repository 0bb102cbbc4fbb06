"""The segmenter's protocol and what it returns: one mask per query found."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from simpact.core.observation import Observation
from simpact.perception.objects import ObjectQuery


@dataclass(frozen=True, eq=False)
class Segment:
    name: str  # the query's name
    mask: np.ndarray  # (H, W) bool
    score: float  # 0..1, higher is a better match
    member: int | None = None  # for a plural group query: which member (0, 1, ...), else None


@runtime_checkable
class Segmenter(Protocol):
    def segment(self, observation: Observation, queries: Sequence[ObjectQuery]) -> tuple[Segment, ...]:
        """One segment per query found (one per member for a plural query); a query with no match is left out."""
        ...
