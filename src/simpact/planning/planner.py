"""Algorithm 1 (Action Planning via Simulation-enabled VLM): sample K proposals, roll them out in parallel, then up to
K_max - K optimization iterations, each rolled out and judged, stopping at the first success.

``plan(observation, vlm=..., config=...)`` perceives the scene (unless one is given), runs the planner variant
named in the config (``simpact.planning.variants``) on a ``Session`` and returns a frozen ``PlanResult``.

Choice of the returned plan (all variants): the first step whose verdict is a success; otherwise the judged step
with the highest score (ties: the latest); otherwise the latest simulated step whose rollout ran to the end;
otherwise the latest step that has waypoints; otherwise no plan (``PlanResult.proposal is None``).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from simpact.actions.action2pose import MotionLimits, action_to_waypoints
from simpact.actions.parse import extract_json, parse_proposals
from simpact.actions.primitives import ActionProposal
from simpact.core.observation import Observation
from simpact.core.scene import SceneSpec
from simpact.core.types import Waypoint
from simpact.errors import SimpactError, VLMError
from simpact.planning.context import (
    Figures,
    perceived_free_ends,
    perceived_roles,
    proposal_json,
    rollout_entry,
    scene_context,
)
from simpact.planning.rollouts import RolloutRunner, StartMethod, default_workers
from simpact.planning.rundir import JournaledBackend, RunDir
from simpact.sim.protocol import RecordOptions, Rollout
from simpact.vlm.protocol import VLMBackend, VLMReply, VLMRequest
from simpact.vlm.schemas import drop_nulls

Stage = Literal["sample", "gaussian", "optimize", "cem"]


class RecordSettings(BaseModel):
    """What every planning rollout records (see ``simpact.sim.protocol.RecordOptions``)."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    screenshots: bool = True
    camera: str | None = None
    width: int = Field(512, ge=16, description="screenshot size; at the VLM's image_max_side no resize is needed")
    height: int = Field(384, ge=16)
    animation: Literal["gif"] | None = Field(None, description="also write rollout.gif per rollout dir (costs about "
                                             "0.2 s each); the report animates the snapshots without it")
    frames_every_s: float | None = Field(None, gt=0)

    contacts: bool = Field(True, description="report contact between every pair of objects and gripper-object")

    def options(self, object_names: Sequence[str] = ()) -> RecordOptions:
        names = list(object_names)
        pairs = [("gripper", n) for n in names] + [(a, b) for i, a in enumerate(names) for b in names[i + 1:]]
        return RecordOptions(screenshots=self.screenshots, camera=self.camera, width=self.width, height=self.height,
                             frames_every_s=self.frames_every_s, contact_pairs=tuple(pairs) if self.contacts else ())


class GaussianConfig(BaseModel):
    """Uninformed sampling of gripper pose deltas (the no_sampler ablation and CEM's initial distribution)."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    multiplier: int = Field(5, ge=1, description="no_sampler draws multiplier x K samples (the paper: 5x)")
    n_steps: int = Field(3, ge=1, description="6-D moves per sample")
    translation_std_m: float = Field(0.08, gt=0)
    rotation_std_rad: float = Field(0.3, ge=0)


class CEMConfig(BaseModel):
    """Prompting-with-the-Future's CEM: the VLM only picks the best of each group."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    samples: int = Field(81, ge=2)
    shown: int = Field(36, ge=1)
    group_size: int = Field(6, ge=2)
    iterations: int = Field(3, ge=1)
    n_steps: int = Field(3, ge=1)
    translation_std_m: float = Field(0.08, gt=0)
    rotation_std_rad: float = Field(0.3, ge=0)
    covariance_reg: float = Field(1e-5, ge=0, description="added to the refitted covariance's diagonal")

    @model_validator(mode="after")
    def _groups(self) -> CEMConfig:
        if self.shown > self.samples or self.shown % self.group_size:
            raise ValueError(f"cem.shown={self.shown} must be <= samples and a multiple of group_size={self.group_size}")
        return self


class PlannerConfig(BaseModel):
    """Planner settings. ``k`` initial proposals from ceil(k / proposals_per_call) sampling calls, then up to
    ``k_max - k`` optimization iterations."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    variant: str = "simpact"
    k: int = Field(10, ge=1)
    k_max: int = Field(13, ge=1)
    proposals_per_call: int = Field(2, ge=1)
    workers: int = Field(default_factory=default_workers, ge=0, description="rollout processes; <= 1 runs in-process")
    start_method: StartMethod = "forkserver"
    image_max_side: int = Field(512, ge=32, description="images are downscaled to this longest side before sending")
    max_images: int = Field(64, ge=1, description="screenshots per optimizer/select request; beyond it final "
                                                  "screenshots only, latest rollouts first")
    seed: int = 0
    record: RecordSettings = RecordSettings()
    judge_initial: bool = Field(False, description="also judge the K initial rollouts and stop at a success there "
                                                   "(Algorithm 1 judges only optimized ones)")
    perceive_with_vlm: bool = Field(True, description="ask the VLM the physics questions Q1-Q5 during perception")
    max_repairs: int = Field(2, ge=0)
    motion: MotionLimits = MotionLimits()
    gaussian: GaussianConfig = GaussianConfig()
    cem: CEMConfig = CEMConfig()

    @model_validator(mode="after")
    def _kmax(self) -> PlannerConfig:
        if self.k_max < self.k:
            raise ValueError(f"k_max={self.k_max} must be >= k={self.k} (k_max - k optimization iterations)")
        return self


@dataclass(frozen=True)
class StepVerdict:
    success: bool
    reasoning: str = ""
    score: float = 0.0
    source: Literal["judge", "verify", "select", "rollout"] = "judge"

    def to_json(self) -> dict[str, Any]:
        return {"success": self.success, "reasoning": self.reasoning, "score": round(self.score, 4),
                "source": self.source}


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
            "index": self.index, "stage": self.stage, "iteration": self.iteration,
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
    optimization, judging (VLM time by role), overhead (the rest) and total."""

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

    def summary(self) -> dict[str, Any]:
        return {
            "variant": self.variant, "success": self.success, "chosen_index": self.chosen_index, "reason": self.reason,
            "vlm_calls": self.vlm_calls, "rollouts": self.rollouts, "resumed_calls": self.resumed_calls,
            "resumed_rollouts": self.resumed_rollouts, "proposals": len(self.history),
            "seconds": {k: round(v, 4) for k, v in self.seconds.items()}, "tokens": dict(self.tokens),
        }

    def to_json(self) -> dict[str, Any]:
        return {
            **self.summary(), "instruction": self.instruction,
            "proposal": proposal_json(self.proposal) if self.proposal is not None else None,
            "waypoints": [w.to_context() for w in self.waypoints],
            "verdict": self.verdict.to_json() if self.verdict is not None else None,
            "history": [s.to_json() for s in self.history],
        }


_ACTION_FAILURES = (SimpactError, ValueError, TypeError, KeyError, IndexError, AttributeError, ArithmeticError,
                    RecursionError)


class Session:
    """The state of one planning run that the stages of every variant share: scene context, history, the
    journaled VLM, the rollout runner and the run directory."""

    def __init__(self, observation: Observation, scene: SceneSpec, config: PlannerConfig, vlm: JournaledBackend,
                 run: RunDir | None, labels: Mapping[str, Any] | None = None):
        self.observation, self.scene, self.config, self.vlm, self.run = observation, scene, config, vlm, run
        self.instruction = observation.instruction
        labels = labels or {}
        self.context = scene_context(scene, observation, roles=labels.get("roles") or None,
                                     free_ends=labels.get("free_ends") or None)
        self.start = observation.gripper
        self.workspace = observation.workspace
        self.rng = np.random.default_rng(config.seed)
        self.history: list[PlanStep] = []
        self.chosen: int | None = None  # set by a stage that decides (select, verify); else chosen by the rule
        self.stop = False  # a stage found a success
        self.errors: list[str] = []
        rigid = [o.name for o in scene.objects]
        self.runner = RolloutRunner(scene, config.record.options(rigid), workers=config.workers,
                                    start_method=config.start_method, run=run, animation=config.record.animation)
        self._timestamp = run.timestamp if run is not None else "0"
        self._downscaled: dict[int, tuple[Any, Any]] = {}  # id(image) -> (image, downscaled): each image once

    # --- VLM -----------------------------------------------------------------------------------------------
    def ask(self, request: VLMRequest,
            validate: Callable[[Any], None] | None = None) -> tuple[VLMReply | None, str | None, str | None]:
        """(validated reply, None, None), or (None, error, the model's last raw answer). Nothing the model returns
        raises out of here; a backend's own configuration error (e.g. the offline stand-in refusing a task) does."""
        from simpact.vlm.policy import RetryPolicy, complete_validated, policy_for

        base = policy_for(self.vlm)
        policy = RetryPolicy(**{**base.model_dump(), "max_repairs": self.config.max_repairs})
        try:
            return complete_validated(self.vlm, request, validate=validate, policy=policy), None, None
        except VLMError as exc:
            self.errors.append(f"{request.role}: {exc}")
            return None, str(exc), exc.raw_text

    def figures(self) -> Figures:
        return Figures(self.config.image_max_side, self._downscaled)

    def image(self, figures: Figures) -> None:
        figures.add(self.observation.rgb)

    # --- proposals -------------------------------------------------------------------------------------------
    def waypoints_for(self, proposal: ActionProposal) -> tuple[Waypoint, ...]:
        return tuple(action_to_waypoints(proposal.action_sequence, self.start, workspace=self.workspace,
                                         limits=self.config.motion))

    def add(self, stage: Stage, proposal: ActionProposal | None, *, error: str | None = None, iteration: int = 0,
            params: Sequence[float] = ()) -> int:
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
        self.history.append(PlanStep(i, stage, proposal, wps, error=error, iteration=iteration,
                                     params=tuple(float(v) for v in params)))
        return i

    def add_from_reply(self, stage: Stage, reply: VLMReply | None, error: str | None, raw: str | None,
                       expected: int, iteration: int = 0) -> list[int]:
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
        return rollout_entry(s.index, s.proposal, s.rollout, self.scene,
                             verdict=s.verdict.to_json() if s.verdict is not None else None, error=s.error,
                             timestamp=self._timestamp, figures=figures, final_only=final_only)

    def set_verdict(self, i: int, verdict: StepVerdict | None) -> None:
        self.history[i] = dataclasses.replace(self.history[i], verdict=verdict)

    def judge(self, i: int) -> StepVerdict | None:
        """VLM role "judge" on step ``i``'s rollout; a rollout that diverged fails without a call."""
        from simpact.vlm.prompts import judge_outcome, judge_prompt
        from simpact.vlm.schemas import JudgeWire

        s = self.history[i]
        if s.rollout is None:
            return None
        if not s.rollout.ok:
            v = StepVerdict(False, f"the rollout failed: {s.rollout.failure}", 0.0, "rollout")
            self.set_verdict(i, v)
            return v
        figures = self.figures()
        entry = self.entry(i, figures, final_only=True)
        snaps = entry["context"]["snapshots"]
        outcome = judge_outcome(entry["initial"], snaps[-1] if snaps else entry["initial"],
                                entry["context"].get("contacts"), rollout_index=s.index)
        system, text = judge_prompt(self.instruction, self.context, outcome,
                                    image_names=figures.names or ("(no image)",))
        req = VLMRequest(role="judge", system=system, text=text, images=tuple(figures.images),
                         image_names=tuple(figures.names), schema=JudgeWire,
                         context={"instruction": self.instruction, "scene": self.context, "outcome": outcome})
        reply, _, _ = self.ask(req)
        if reply is None or reply.parsed is None:
            return None
        p = reply.parsed
        v = StepVerdict(bool(p.success), str(p.reasoning), float(p.score), "judge")  # type: ignore[attr-defined]
        self.set_verdict(i, v)
        return v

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


def perceive_scene(observation: Observation, vlm: VLMBackend | None):
    """``simpact.perception.perceive`` with the VLM's calls (if any) under the failure policy's retries."""
    from simpact.perception.pipeline import perceive

    return perceive(observation, vlm=PolicyBackend(vlm) if vlm is not None else None)


def plan(observation: Observation, vlm: VLMBackend | None = None, config: PlannerConfig | None = None, *,
         scene: SceneSpec | None = None, run_dir: str | Path | None = None,
         progress: Callable[[str], None] | None = None, perceived: Any = None) -> PlanResult:
    """Plan one action sequence for ``observation`` (Algorithm 1 or the configured variant).

    ``vlm`` defaults to ``simpact.vlm.default_backend()`` (the offline stand-in). ``scene`` skips perception;
    ``perceived`` (a ``PerceivedScene``) does too and also gives the object roles for the context. With ``run_dir`` everything is
    written there as it goes, and a run interrupted there resumes without repeating finished calls or rollouts.
    """
    from simpact.planning.variants import get as get_variant

    cfg = config or PlannerConfig()
    variant = get_variant(cfg.variant)
    if vlm is None:
        from simpact.vlm.registry import default_backend

        vlm = default_backend()
    say = progress or (lambda msg: None)
    t_start = time.perf_counter()
    run = RunDir(run_dir, cfg.variant) if run_dir is not None else None
    journal = JournaledBackend(vlm, run)
    if perceived is not None and scene is None:
        scene = perceived.scene
    t0 = time.perf_counter()
    labels: dict[str, Any] | None = None  # object roles and rope free ends from perception, for the context
    if perceived is not None:
        labels = {"roles": perceived_roles(perceived), "free_ends": perceived_free_ends(perceived)}
    if run is not None:
        run.save_observation(observation)
        if scene is None and (scene := run.load_scene()) is not None:
            labels = run.read_json("scene/labels.json")  # a resumed run rebuilds the very same context
    if scene is None:
        say("perceiving the scene")
        perceived = perceive_scene(observation, journal if cfg.perceive_with_vlm else None)
        scene = perceived.scene
        labels = {"roles": perceived_roles(perceived), "free_ends": perceived_free_ends(perceived)}
        if run is not None:
            run.save_scene(scene, extra=perceived.summary())
    elif run is not None and not (run.root / "scene" / "scene.json").exists():
        run.save_scene(scene, extra=perceived.summary() if perceived is not None else None)
    if run is not None and labels is not None and not (run.root / "scene" / "labels.json").exists():
        run.write_json("scene/labels.json", labels)
    t_perception = time.perf_counter() - t0
    session = Session(observation, scene, cfg, journal, run, labels)
    try:
        variant.run(session, say)
    finally:
        session.runner.close()
    index, reason = session.choose()
    step = session.history[index] if index is not None else None
    total = time.perf_counter() - t_start
    by_role = dict(journal.stats.seconds_by_role or {})
    seconds = {
        "perception": t_perception,
        "sampling": by_role.get("sample", 0.0),
        "rollouts": session.runner.seconds,
        "optimization": by_role.get("optimize", 0.0) + by_role.get("select", 0.0),
        "judging": by_role.get("judge", 0.0) + by_role.get("verify", 0.0),
    }
    seconds["overhead"] = max(0.0, total - sum(seconds.values()))
    seconds["total"] = total
    tokens = {"input": journal.stats.input_tokens, "output": journal.stats.output_tokens,
              "by_role": dict(journal.stats.tokens_by_role or {})}
    success = bool(step is not None and step.verdict is not None and step.verdict.success)
    result = PlanResult(
        variant=cfg.variant, instruction=observation.instruction, success=success,
        proposal=step.proposal if step else None, waypoints=step.waypoints if step else (),
        rollout=step.rollout if step else None, verdict=step.verdict if step else None, chosen_index=index,
        history=tuple(session.history), scene=scene, seconds=seconds, tokens=tokens,
        vlm_calls=journal.stats.calls + journal.stats.resumed, rollouts=session.runner.count + session.runner.resumed,
        resumed_calls=journal.stats.resumed, resumed_rollouts=session.runner.resumed, reason=reason,
        run_dir=str(run.root) if run is not None else None, context=session.context,
    )
    if run is not None:
        run.write_json("plan.json", {"proposal": proposal_json(result.proposal) if result.proposal else None,
                                     "waypoints": [w.to_context() for w in result.waypoints],
                                     "chosen_index": index, "reason": reason})
        run.write_json("result.json", {**result.to_json(), "errors": session.errors[:200],
                                       "config": cfg.model_dump(mode="json")})
        run.write_json("timings.json", result.summary()["seconds"])
        run.set_status("done")
    return result


def n_sampling_calls(config: PlannerConfig) -> int:
    return math.ceil(config.k / config.proposals_per_call)
