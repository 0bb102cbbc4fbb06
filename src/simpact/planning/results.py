"""The planner's frozen answers: a verdict on one step, one step of the history, and the whole ``PlanResult``."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

from simpact.actions.primitives import ActionProposal
from simpact.core.frames import TableFrame
from simpact.core.scene import SceneSpec
from simpact.core.types import Waypoint
from simpact.planning.context import proposal_json
from simpact.sim.protocol import Rollout

Stage = Literal["sample", "gaussian", "optimize", "cem"]


@dataclass(frozen=True)
class StepVerdict:
    success: bool
    reasoning: str = ""
    score: float = 0.0
    source: Literal["judge", "verify", "select", "rollout"] = "judge"

    def to_json(self) -> dict[str, Any]:
        return {
            "success": self.success,
            "reasoning": self.reasoning,
            "score": round(self.score, 4),
            "source": self.source,
        }


@dataclass(frozen=True, eq=False)
class PlanStep:
    """One proposal in the history: how it came about, its waypoints, rollout, verdict, or why it failed."""

    index: int
    stage: Stage
    proposal: ActionProposal | None
    waypoints: tuple[Waypoint, ...] = ()
    rollout: Rollout | None = None
    rollout_dir: str | None = None
    verdict: StepVerdict | None = None
    error: str | None = None
    iteration: int = 0
    params: tuple[float, ...] = ()  # sampled parameter vector (gaussian, cem)

    def to_json(self) -> dict[str, Any]:
        return {
            "index": self.index,
            "stage": self.stage,
            "iteration": self.iteration,
            "proposal": proposal_json(self.proposal) if self.proposal is not None else None,
            "waypoints": [w.to_context() for w in self.waypoints],
            "rollout_dir": self.rollout_dir,
            "rollout_ok": None if self.rollout is None else self.rollout.ok,
            "rollout_failure": None if self.rollout is None else self.rollout.failure,
            "verdict": self.verdict.to_json() if self.verdict is not None else None,
            "error": self.error,
        }


@dataclass(frozen=True, eq=False)
class PlanResult:
    """The planner's answer and everything that led to it. ``seconds`` has perception, sampling, rollouts,
    optimization, judging (VLM time by role), overhead (the rest) and total.

    Frames: ``waypoints`` are in the observation's world frame, ready to execute; everything else (``scene``,
    ``history`` and its rollouts, ``context``, ``waypoints_table``) is in the planning (table) frame ``frame``
    (``simpact.core.frames``), z = 0 on the table.
    """

    variant: str
    instruction: str
    success: bool
    proposal: ActionProposal | None
    waypoints: tuple[Waypoint, ...]
    rollout: Rollout | None
    verdict: StepVerdict | None
    chosen_index: int | None
    history: tuple[PlanStep, ...]
    scene: SceneSpec
    seconds: Mapping[str, float]
    tokens: Mapping[str, Any]
    vlm_calls: int
    rollouts: int
    resumed_calls: int = 0
    resumed_rollouts: int = 0
    reason: str = ""
    run_dir: str | None = None
    context: Mapping[str, Any] = dataclasses.field(default_factory=dict)  # the scene context the VLM was sent
    frame: TableFrame = dataclasses.field(default_factory=TableFrame.identity)
    waypoints_table: tuple[Waypoint, ...] = ()  # the chosen waypoints in the planning frame
    # The run's VLM use (``simpact.planning.journal.CallStats.to_json``): calls, tokens and cost per stage.
    vlm: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    stopped: str | None = None  # why the run stopped early (a budget limit): the plan is the best so far

    def summary(self) -> dict[str, Any]:
        return {
            "variant": self.variant,
            "success": self.success,
            "chosen_index": self.chosen_index,
            "reason": self.reason,
            "vlm_calls": self.vlm_calls,
            "rollouts": self.rollouts,
            "resumed_calls": self.resumed_calls,
            "resumed_rollouts": self.resumed_rollouts,
            "proposals": len(self.history),
            "seconds": {k: round(v, 4) for k, v in self.seconds.items()},
            "tokens": dict(self.tokens),
            "vlm": dict(self.vlm),
            "stopped": self.stopped,
        }

    def to_json(self) -> dict[str, Any]:
        return {
            **self.summary(),
            "instruction": self.instruction,
            "proposal": proposal_json(self.proposal) if self.proposal is not None else None,
            "waypoints": [w.to_context() for w in self.waypoints],
            "waypoints_table": [w.to_context() for w in self.waypoints_table],
            "frame": self.frame.to_json(),
            "verdict": self.verdict.to_json() if self.verdict is not None else None,
            "history": [s.to_json() for s in self.history],
        }
