"""The offline stand-in's task strategies, one module each: the seven lab tasks' (matched by pattern), then the
generic ones (push, pull, pick, place, stack, upright; matched by the form of :mod:`simpact.offline.grammar`).

``STRATEGIES`` is the explicit list; :func:`match_task` picks the first that matches, and anything else needs a
real VLM.
"""

from __future__ import annotations

from simpact.errors import SimpactError
from simpact.offline import grammar
from simpact.offline.strategies.avoid import AvoidTask
from simpact.offline.strategies.base import Judgement, OfflineTask, read_params
from simpact.offline.strategies.bowl import BowlTask
from simpact.offline.strategies.carry import PickTask, PlaceTask, StackTask
from simpact.offline.strategies.dough import DoughTask
from simpact.offline.strategies.generic import GenericTask
from simpact.offline.strategies.move import MoveTask, PullTask
from simpact.offline.strategies.pivot import PivotTask
from simpact.offline.strategies.push import PushTask
from simpact.offline.strategies.rope import RopeTask
from simpact.offline.strategies.sweep import SweepTask
from simpact.offline.strategies.upright import UprightTask

STRATEGIES: tuple[OfflineTask, ...] = (
    PushTask(),
    BowlTask(),
    PivotTask(),
    RopeTask(),
    DoughTask(),
    AvoidTask(),
    SweepTask(),
    # Generic forms, after the lab's patterns (a lab instruction keeps its own strategy).
    UprightTask(),
    StackTask(),
    PlaceTask(),
    PickTask(),
    MoveTask(),
    PullTask(),
)


def match_task(instruction: str) -> OfflineTask:
    """The first strategy that matches; anything else needs a real VLM (the error names the known forms)."""
    for t in STRATEGIES:
        if t.matches(instruction):
            return t
    lab = [t.name for t in STRATEGIES if not isinstance(t, GenericTask)]
    raise SimpactError(
        f"the offline backend (a deterministic stand-in, not a VLM) knows the instruction patterns of the lab "
        f"tasks ({', '.join(lab)}) and these generic forms: {grammar.forms_text()}; it cannot plan "
        f"{instruction!r}. Use a VLM backend, e.g. --vlm gemini:MODEL or --vlm openai:MODEL --base-url URL"
    )


__all__ = ["STRATEGIES", "Judgement", "OfflineTask", "match_task", "read_params"]
