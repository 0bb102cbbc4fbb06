"""The state one planning run shares between the stages of every variant (``Session``), and perception routed
through the VLM failure policy (``perceive_scene``).

Choice of the returned plan (``Session.choose``, all variants): the first step whose verdict is a success;
otherwise the judged step with the highest score (ties: the latest); otherwise the latest simulated step whose
rollout ran to the end; otherwise the latest step that has waypoints; otherwise no plan.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

from simpact.actions.action2pose import action_to_waypoints
from simpact.actions.parse import extract_json, parse_proposals
from simpact.actions.primitives import ActionProposal
from simpact.core.observation import Observation
from simpact.core.scene import SceneSpec
from simpact.core.types import Waypoint
from simpact.errors import SimpactError, VLMError
from simpact.planning.config import PlannerConfig
from simpact.planning.context import Figures, rollout_entry, scene_context
from simpact.planning.journal import JournaledBackend
from simpact.planning.results import PlanStep, Stage, StepVerdict
from simpact.planning.rollouts import RolloutRunner
from simpact.planning.rundir import RunDir
from simpact.vlm.protocol import VLMBackend, VLMReply, VLMRequest
from simpact.vlm.schemas import drop_nulls

_ACTION_FAILURES = (
    SimpactError,
    ValueError,
    TypeError,
    KeyError,
    IndexError,
    AttributeError,
    ArithmeticError,
    RecursionError,
)

Validate = Callable[[Any], None]
Answer = tuple[VLMReply | None, str | None, str | None]


class Session:
    """The state of one planning run that the stages of every variant share: scene context, history, the
    journaled VLM, the rollout runner and the run directory."""

    def __init__(
        self,
        observation: Observation,
        scene: SceneSpec,
        config: PlannerConfig,
        vlm: JournaledBackend,
        run: RunDir | None,
        labels: Mapping[str, Any] | None = None,
    ):
        self.observation, self.scene, self.config, self.vlm, self.run = observation, scene, config, vlm, run
        self.instruction = observation.instruction
        labels = labels or {}
        self.context = scene_context(
            scene,
            observation,
            roles=labels.get("roles") or None,
            free_ends=labels.get("free_ends") or None,
            hidden_ends=labels.get("hidden_ends") or None,
        )
        self.start = observation.gripper
        self.workspace = observation.workspace
        self.rng = np.random.default_rng(config.seed)
        self.history: list[PlanStep] = []
        self.chosen: int | None = None  # set by a stage that decides (select, verify); else chosen by the rule
        self.stop = False  # a stage found a success
        self.errors: list[str] = []
        rigid = [o.name for o in scene.objects]
        self.runner = RolloutRunner(
            scene,
            config.record.options(rigid),
            workers=config.workers,
            start_method=config.start_method,
            run=run,
            animation=config.record.animation,
        )
        self._timestamp = run.timestamp if run is not None else "0"
        self._downscaled: dict[int, tuple[Any, Any]] = {}  # id(image) -> (image, downscaled): each image once

    # --- VLM -----------------------------------------------------------------------------------------------
    def ask(self, request: VLMRequest, validate: Validate | None = None) -> Answer:
        """(validated reply, None, None), or (None, error, the model's last raw answer). Nothing the model returns
        raises out of here; a backend's own configuration error (e.g. the offline stand-in refusing a task) and
        ``BudgetExceeded`` do."""
        return self.ask_many([(request, validate)])[0]

    def _ask(self, request: VLMRequest, validate: Validate | None) -> Answer:
        from simpact.vlm.policy import RetryPolicy, complete_validated, policy_for

        base = policy_for(self.vlm)
        policy = RetryPolicy(**{**base.model_dump(), "max_repairs": self.config.max_repairs})
        try:
            return complete_validated(self.vlm, request, validate=validate, policy=policy), None, None
        except VLMError as exc:
            return None, str(exc), exc.raw_text

    def ask_many(self, items: Sequence[tuple[VLMRequest, Validate | None]]) -> list[Answer]:
        """``ask`` for independent requests, at most ``config.concurrency`` at a time; answers in the given order.
        Every call started is allowed to finish (and is journaled) before an exception of one of them is raised."""
        items = list(items)
        reserve = getattr(self.vlm, "reserve", None)
        if reserve is not None and len(items) > 1:
            reserve([r for r, _ in items])
        workers = min(len(items), self.config.concurrency)
        if workers <= 1:
            answers = [self._ask(r, v) for r, v in items]
        else:
            with ThreadPoolExecutor(max_workers=workers, thread_name_prefix="simpact-vlm") as pool:
                futures = [pool.submit(self._ask, r, v) for r, v in items]
            failures = [e for f in futures if (e := f.exception()) is not None]
            if failures:
                raise failures[0]
            answers = [f.result() for f in futures]
        for (r, _), (_, err, _) in zip(items, answers, strict=True):
            if err is not None:
                self.errors.append(f"{r.role}: {err}")
        return answers

    def figures(self) -> Figures:
        return Figures(self.config.image_max_side, self._downscaled)

    def image(self, figures: Figures) -> None:
        figures.add(self.observation.rgb)

    # --- proposals -------------------------------------------------------------------------------------------
    def waypoints_for(self, proposal: ActionProposal) -> tuple[Waypoint, ...]:
        return tuple(
            action_to_waypoints(
                proposal.action_sequence, self.start, workspace=self.workspace, limits=self.config.motion
            )
        )

    def add(
        self,
        stage: Stage,
        proposal: ActionProposal | None,
        *,
        error: str | None = None,
        iteration: int = 0,
        params: Sequence[float] | np.ndarray = (),
    ) -> int:
        """Append a step; its waypoints are computed here (an infeasible proposal is kept with its error)."""
        wps: tuple[Waypoint, ...] = ()
        if proposal is not None and error is None:
            try:
                wps = self.waypoints_for(proposal)
                if not wps:
                    error = "the proposal has no actions"
            except _ACTION_FAILURES as exc:
                error = f"{type(exc).__name__}: {exc}"
        i = len(self.history)
        self.history.append(
            PlanStep(i, stage, proposal, wps, error=error, iteration=iteration, params=tuple(float(v) for v in params))
        )
        return i

    def add_from_reply(
        self,
        stage: Stage,
        reply: VLMReply | None,
        error: str | None,
        raw: str | None,
        expected: int,
        iteration: int = 0,
    ) -> list[int]:
        """Steps for the proposals of one sampling/optimizer reply; a failed reply is salvaged proposal by proposal
        from its raw text, and whatever cannot be used is recorded as an error step."""
        out: list[int] = []
        if reply is not None:
            try:
                from simpact.vlm.schemas import to_proposal_set

                props = list(to_proposal_set(reply.parsed if reply.parsed is not None else reply.text).action_proposals)
            except _ACTION_FAILURES as exc:
                props, error = [], f"{type(exc).__name__}: {exc}"
            for p in props[:expected]:
                out.append(self.add(stage, p, iteration=iteration))
            if out:
                return out
        items: list[Any] = []
        if raw:
            try:
                data = extract_json(raw)
                items = data.get("action_proposals", []) if isinstance(data, dict) else []
                items = items if isinstance(items, list) else []
            except _ACTION_FAILURES:
                items = []
        for item in items[:expected]:
            try:
                p = parse_proposals({"action_proposals": [drop_nulls(item)]}).action_proposals[0]
                out.append(self.add(stage, p, iteration=iteration))
            except _ACTION_FAILURES as exc:
                out.append(self.add(stage, None, error=f"{type(exc).__name__}: {exc}", iteration=iteration))
        if not out:
            out.append(self.add(stage, None, error=error or "no usable proposal", iteration=iteration))
        return out

    # --- rollouts --------------------------------------------------------------------------------------------
    def simulate(self, indices: Sequence[int]) -> None:
        todo = [i for i in indices if self.history[i].waypoints and self.history[i].rollout is None]
        if not todo:
            return
        results = self.runner.run_many([self.history[i].waypoints for i in todo])
        for i, (r, d) in zip(todo, results, strict=True):
            self.history[i] = dataclasses.replace(self.history[i], rollout=r, rollout_dir=d)

    # --- context ---------------------------------------------------------------------------------------------
    def entry(self, i: int, figures: Figures | None = None, final_only: bool = False) -> dict[str, Any]:
        s = self.history[i]
        return rollout_entry(
            s.index,
            s.proposal,
            s.rollout,
            self.scene,
            verdict=s.verdict.to_json() if s.verdict is not None else None,
            error=s.error,
            timestamp=self._timestamp,
            figures=figures,
            final_only=final_only,
        )

    def set_verdict(self, i: int, verdict: StepVerdict | None) -> None:
        self.history[i] = dataclasses.replace(self.history[i], verdict=verdict)

    def judge(self, i: int) -> StepVerdict | None:
        """VLM role "judge" on step ``i``'s rollout; a rollout that diverged fails without a call."""
        return self.judge_many([i])[0]

    def judge_many(self, indices: Sequence[int]) -> list[StepVerdict | None]:
        """Judge the rollouts of ``indices`` (independent of each other: concurrently); verdicts in that order."""
        from simpact.vlm.schemas import JudgeWire

        out: list[StepVerdict | None] = [None] * len(indices)
        asks: list[tuple[int, VLMRequest]] = []
        for n, i in enumerate(indices):
            s = self.history[i]
            if s.rollout is None:
                continue
            if not s.rollout.ok:
                out[n] = StepVerdict(False, f"the rollout failed: {s.rollout.failure}", 0.0, "rollout")
                self.set_verdict(i, out[n])
                continue
            asks.append((n, self._judge_request(i)))
        answers = self.ask_many([(req, None) for _, req in asks])
        for (n, _), (reply, _, _) in zip(asks, answers, strict=True):
            p = reply.parsed if reply is not None else None
            if isinstance(p, JudgeWire):
                out[n] = StepVerdict(bool(p.success), str(p.reasoning), float(p.score), "judge")
                self.set_verdict(indices[n], out[n])
        return out

    def _judge_request(self, i: int) -> VLMRequest:
        from simpact.vlm.prompts import judge_outcome, judge_prompt
        from simpact.vlm.schemas import JudgeWire

        s = self.history[i]
        figures = self.figures()
        entry = self.entry(i, figures, final_only=True)
        snaps = entry["context"]["snapshots"]
        outcome = judge_outcome(
            entry["initial"],
            snaps[-1] if snaps else entry["initial"],
            entry["context"].get("contacts"),
            rollout_index=s.index,
        )
        system, text = judge_prompt(
            self.instruction, self.context, outcome, image_names=figures.names or ("(no image)",)
        )
        return VLMRequest(
            role="judge",
            system=system,
            text=text,
            images=tuple(figures.images),
            image_names=tuple(figures.names),
            schema=JudgeWire,
            context={"instruction": self.instruction, "scene": self.context, "outcome": outcome},
        )

    # --- the answer ------------------------------------------------------------------------------------------
    def choose(self) -> tuple[int | None, str]:
        if self.chosen is not None:
            return self.chosen, "chosen by the variant's selection stage"
        h = self.history
        for s in h:
            if s.verdict is not None and s.verdict.success:
                return s.index, "first step judged successful"
        judged = [s for s in h if s.verdict is not None]
        if judged:
            best = max(judged, key=lambda s: (s.verdict.score, s.index))  # type: ignore[union-attr]
            return best.index, "no success: the judged step with the highest score"
        ok = [s for s in h if s.rollout is not None and s.rollout.ok]
        if ok:
            return ok[-1].index, "no verdict: the latest rollout that ran to the end"
        feasible = [s for s in h if s.waypoints]
        if feasible:
            return feasible[-1].index, "nothing simulated: the latest feasible proposal"
        return None, "no usable proposal"


class PolicyBackend:
    """Routes a backend's calls through the failure policy's transport retries (any failure becomes one
    ``VLMError``), for callers such as perception that call ``complete`` directly, parse the reply themselves and
    fall back on ``VLMError``."""

    def __init__(self, inner: Any):
        self.inner, self.name, self.model = inner, getattr(inner, "name", "vlm"), getattr(inner, "model", "")
        self.options = getattr(inner, "options", None)

    def complete(self, request: VLMRequest) -> VLMReply:
        from simpact.vlm.policy import complete_with_retries, policy_for

        return complete_with_retries(self.inner, request, policy_for(self.inner))


def perceive_scene(observation: Observation, vlm: VLMBackend | None, known: Mapping[str, Any] | None = None):
    """``simpact.perception.perceive`` of an observation already in the planning (table) frame, with the VLM's
    calls (if any) under the failure policy's retries; ``known``: the rigid objects as perceived before an action
    (``PerceptionMemory.known``)."""
    from simpact.core.frames import TableFrame
    from simpact.perception.pipeline import perceive

    return perceive(
        observation, vlm=PolicyBackend(vlm) if vlm is not None else None, frame=TableFrame.identity(), known=known
    )
