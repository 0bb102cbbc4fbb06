"""The offline stand-in's task strategies, one module each, matched to an instruction by pattern.

``STRATEGIES`` is the explicit list; :func:`match_task` picks the first whose pattern matches, and anything else
needs a real VLM.
"""

from __future__ import annotations

from simpact.errors import SimpactError
from simpact.offline.strategies.avoid import AvoidTask
from simpact.offline.strategies.base import Judgement, OfflineTask, read_params
from simpact.offline.strategies.bowl import BowlTask
from simpact.offline.strategies.dough import DoughTask
from simpact.offline.strategies.pivot import PivotTask
from simpact.offline.strategies.push import PushTask
from simpact.offline.strategies.rope import RopeTask
from simpact.offline.strategies.sweep import SweepTask

STRATEGIES: tuple[OfflineTask, ...] = (
    PushTask(),
    BowlTask(),
    PivotTask(),
    RopeTask(),
    DoughTask(),
    AvoidTask(),
    SweepTask(),
)


def match_task(instruction: str) -> OfflineTask:
    """The strategy whose instruction pattern matches; anything else needs a real VLM."""
    for t in STRATEGIES:
        if t.pattern.search(instruction or ""):
            return t
    raise SimpactError(
        f"the offline backend (a deterministic stand-in, not a VLM) only knows the instruction patterns of the "
        f"lab tasks ({', '.join(t.name for t in STRATEGIES)}); it cannot plan {instruction!r}. Use a VLM backend, "
        f"e.g. --vlm gemini:MODEL or --vlm openai:MODEL --base-url URL"
    )


__all__ = ["STRATEGIES", "Judgement", "OfflineTask", "match_task", "read_params"]
