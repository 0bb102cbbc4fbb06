"""Replanning with real-world feedback (supplementary "Replanning using Real-world Feedback").

Plan, execute, observe again, re-perceive, and ask the VLM judge (role "judge") whether the task is done, with
the scene context before and after execution; if not, rebuild the simulation from the new observation and plan
again, up to ``max_attempts`` attempts. Only the judge decides: a world's own verdict (the lab's ground truth) is
recorded beside it but never shown to the planner.

Run directory: ``attempt_N/`` is attempt N's planning run; ``attempt_N/after/`` the observation after execution
and ``attempt_N/after/scene/`` its perceived scene; the judge's call is journaled in ``attempt_N/calls``.

Perceiving the outcome asks the VLM only about objects it has not seen before: the objects (Q1) and physical
parameters (Q2-Q5) found for the first observation are reused (``simpact.planning.memory``), so judging a rigid
task's outcome is one call; the objects' sizes perceived before the action tell a stacked object from its support.
One budget (``max_calls``, ``max_cost_usd``) covers every attempt.

With ``identify`` (opt-in), an executed attempt that the judge does not call done is also compared with its own
prediction (``simpact.planning.identify``): where the re-perceived outcome disagrees with the chosen plan's rollout,
a few rollouts of the same waypoints fit one parameter of one involved object, the fit joins the memory and every
later scene carries it (``attempt_N/identification.json`` records the comparison, the candidates and the choice).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pydantic import Field

from simpact.core.observation import Observation
from simpact.core.scene import SceneSpec
from simpact.core.types import Frozen
from simpact.errors import BudgetExceeded, SimpactError
from simpact.perception.frame import estimate_table_frame
from simpact.planning.config import PlannerConfig
from simpact.planning.context import Figures, scene_context
from simpact.planning.identify import Identification, IdentifyConfig, identify
from simpact.planning.journal import Budget, JournaledBackend, merge_vlm
from simpact.planning.memory import PerceptionMemory
from simpact.planning.planner import plan
from simpact.planning.results import PlanResult, StepVerdict
from simpact.planning.rundir import RunDir
from simpact.planning.session import perceive_scene
from simpact.vlm.protocol import VLMBackend, VLMRequest
from simpact.worlds.protocol import World


class ReplanConfig(Frozen):
    max_attempts: int = Field(3, ge=1)
    planner: PlannerConfig = PlannerConfig()
    identify: bool = False  # fit parameters to each executed attempt's outcome before replanning (opt-in)
    identification: IdentifyConfig = IdentifyConfig()


@dataclass(frozen=True, eq=False)
class Attempt:
    index: int
    plan: PlanResult | None  # None when planning this attempt failed
    executed: bool
    judge: StepVerdict | None  # the VLM's verdict on the real outcome
    world_verdict: Any = None  # the executor's own verdict (lab ground truth), never shown to the planner
    seconds: float = 0.0
    note: str = ""
    identification: Identification | None = None  # with ReplanConfig.identify, before the next attempt


@dataclass(frozen=True, eq=False)
class ReplanResult:
    attempts: tuple[Attempt, ...]
    seconds: dict[str, float]
    vlm_calls: int
    rollouts: int
    vlm: dict[str, Any] = field(default_factory=dict)  # calls, tokens and cost per stage over all attempts
    stopped: str | None = None  # a budget limit stopped the loop

    @property
    def done(self) -> bool:
        """The judge says the task is done after the last attempt."""
        last = self.attempts[-1] if self.attempts else None
        return bool(last and last.judge is not None and last.judge.success)

    @property
    def world_success(self) -> bool | None:
        """The executor's verdict after the last executed attempt (None without one)."""
        done = [a for a in self.attempts if a.executed]
        last = done[-1] if done else None
        v = getattr(last.world_verdict, "success", None) if last else None
        return None if v is None else bool(v)


def _objects_snapshot(scene: SceneSpec, gripper, waypoint_index: int) -> dict[str, Any]:
    ctx = scene_context(scene)
    objs = {}
    for name, o in ctx["objects"].items():
        # Rigid objects keep their perceived size: perception fits each observation anew, so an object frame
        # (and which side is "size x") is only meaningful with the size that came with it.
        objs[name] = (
            {"position": o["position"], "orientation": o["orientation"], "size": o["size"]}
            if o["kind"] == "rigid"
            else {k: o[k] for k in ("position", "keypoints", "bbox", "centerline") if k in o}
        )
    return {
        "waypoint_index": waypoint_index,
        "gripper": {
            "position": [round(v, 4) for v in gripper.pose.position],
            "orientation": [round(v, 4) for v in gripper.pose.quat_wxyz],
            "width": round(gripper.width_m, 4),
        },
        "objects": objs,
    }


def judge_real(
    vlm: VLMBackend,
    instruction: str,
    before: SceneSpec,
    before_obs: Observation,
    after: SceneSpec,
    after_obs: Observation,
    result: PlanResult,
    image_max_side: int = 512,
    contacts: Mapping[str, bool] | None = None,
) -> StepVerdict | None:
    """Ask the judge whether the real (executed) outcome fulfils the instruction, exactly as it judges a rollout:
    the scene context the planner was given (before execution), the perceived state before execution as the
    initial snapshot and after it as the final one, and the contacts the world reported during execution
    (only pairs between the gripper and objects of the perceived scene; a world names bodies its own way)."""
    from simpact.vlm.policy import complete_validated
    from simpact.vlm.prompts import judge_outcome, judge_prompt
    from simpact.vlm.schemas import JudgeWire

    n = max(0, len(result.waypoints) - 1)
    final = _objects_snapshot(after, after_obs.gripper, n)
    figs = Figures(image_max_side)
    final["screenshot"] = figs.add(after_obs.rgb)
    known = {"gripper", *before.object_names}
    seen = {k: bool(v) for k, v in (contacts or {}).items() if set(k.split("|")) <= known}
    outcome = judge_outcome(_objects_snapshot(before, before_obs.gripper, -1), final, seen, source="real")
    scene_before = dict(result.context) or scene_context(before, before_obs)
    system, text = judge_prompt(instruction, scene_before, outcome, image_names=figs.names)
    req = VLMRequest(
        role="judge",
        system=system,
        text=text,
        images=tuple(figs.images),
        image_names=tuple(figs.names),
        schema=JudgeWire,
        context={"instruction": instruction, "scene": scene_before, "outcome": outcome},
    )
    try:
        reply = complete_validated(vlm, req)
    except BudgetExceeded:
        raise
    except SimpactError:
        return None
    p = reply.parsed
    return None if p is None else StepVerdict(bool(p.success), str(p.reasoning), float(p.score), "judge")  # type: ignore[attr-defined]


def plan_and_execute(
    executor: World,
    vlm: VLMBackend,
    config: ReplanConfig | None = None,
    *,
    run_dir: str | Path | None = None,
    progress: Callable[[str], None] | None = None,
) -> ReplanResult:
    """Observe, plan, execute, judge the real outcome, and replan from the new observation until done.

    ``executor`` is any :class:`~simpact.worlds.World`. The table frame is measured once, from the first
    observation, and every later observation is planned and judged in it: the table does not move between
    attempts, so objects keep their coordinates. Waypoints reach the world in its own frame."""
    cfg = config or ReplanConfig()
    say = progress or (lambda m: None)
    root = Path(run_dir) if run_dir is not None else None
    seconds = {
        k: 0.0
        for k in ("perception", "sampling", "rollouts", "optimization", "judging", "overhead", "execution", "feedback")
    }
    if cfg.identify:
        seconds["identification"] = 0.0
    attempts: list[Attempt] = []
    calls = rollouts = 0
    usage: list[dict[str, Any]] = []
    stopped: str | None = None
    budget = Budget(cfg.planner.max_calls, cfg.planner.max_cost_usd)
    memory = PerceptionMemory()
    t_all = time.perf_counter()
    obs = executor.observe()
    frame = estimate_table_frame(obs, vlm=vlm)
    scene: SceneSpec | None = None
    perceived: Any = None
    for k in range(1, cfg.max_attempts + 1):
        t0 = time.perf_counter()
        say(f"attempt {k}: planning")
        adir = root / f"attempt_{k}" if root is not None else None
        try:
            result = plan(
                obs,
                vlm=vlm,
                config=cfg.planner,
                scene=scene,
                run_dir=adir,
                progress=say,
                perceived=perceived,
                frame=frame,
                memory=memory,
                budget=budget,
            )
        except BudgetExceeded as exc:
            attempts.append(Attempt(k, None, False, None, None, time.perf_counter() - t0, f"stopped: {exc}"))
            stopped = str(exc)
            break
        except SimpactError as exc:
            if not attempts:
                raise  # nothing was executed: the caller gets the error itself
            # A replan from the new observation failed (an object no longer seen, ...): what was executed stands.
            attempts.append(Attempt(k, None, False, None, None, time.perf_counter() - t0, f"replanning failed: {exc}"))
            break
        for key in ("perception", "sampling", "rollouts", "optimization", "judging", "overhead"):
            seconds[key] += result.seconds.get(key, 0.0)
        calls, rollouts = calls + result.vlm_calls, rollouts + result.rollouts
        usage.append(dict(result.vlm))
        if result.stopped:  # a search cut short by the budget is not executed: rerun with a higher limit
            attempts.append(
                Attempt(k, result, False, None, None, time.perf_counter() - t0, f"stopped: {result.stopped}")
            )
            stopped = result.stopped
            break
        if not result.waypoints:
            attempts.append(Attempt(k, result, False, None, None, time.perf_counter() - t0, "no feasible plan"))
            break
        say(f"attempt {k}: executing {len(result.waypoints)} waypoints")
        t = time.perf_counter()
        try:
            execution = executor.execute(list(result.waypoints))
            fault = getattr(execution, "failure", None)
            after_obs: Observation | None = getattr(execution, "observation", None)
        except Exception as exc:  # noqa: BLE001 - a world that raises mid-motion is a fault, never a crashed loop
            execution, after_obs = None, None
            fault = f"the world raised {type(exc).__name__}: {exc}"
        if not fault and after_obs is None:
            fault = "the world returned no observation after executing"
        seconds["execution"] += time.perf_counter() - t
        if fault:  # the executor faulted (a robot error; the lab's ground truth diverging): nothing to replan from
            attempts.append(
                Attempt(
                    k,
                    result,
                    True,
                    None,
                    getattr(execution, "verdict", None),
                    time.perf_counter() - t0,
                    f"execution failed: {fault}",
                )
            )
            if adir is not None:
                RunDir(adir).write_json(
                    "attempt.json",
                    {
                        "attempt": k,
                        "judge": None,
                        "note": f"execution failed: {fault}",
                        "world_verdict": _verdict_json(getattr(execution, "verdict", None)),
                    },
                )
            break
        assert after_obs is not None  # no fault: the world returned its observation
        t = time.perf_counter()
        run = RunDir(adir) if adir is not None else None
        journal = JournaledBackend(vlm, run, concurrency=cfg.planner.concurrency, budget=budget)
        verdict, note, after_scene, perceived = None, "", None, None
        try:
            if run is not None:
                run.save_observation(after_obs, "after")
            after_scene = run.load_scene("after/scene") if run is not None else None
            after_table = frame.observation_to_table(after_obs)  # judged in the planning frame, as planned
            if after_scene is None:  # the objects and their parameters are known: only new ones are asked about
                perceived = perceive_scene(
                    after_table,
                    memory.wrap(journal) if cfg.planner.perceive_with_vlm else None,
                    known=memory.known_objects(),  # stacked objects told apart by their sizes before the action
                )
                after_scene = perceived.scene
                if run is not None:
                    run.save_scene(after_scene, "after/scene", extra=perceived.summary())
            verdict = judge_real(
                journal,
                obs.instruction,
                result.scene,
                frame.observation_to_table(obs),
                after_scene,
                after_table,
                result,
                cfg.planner.image_max_side,
                contacts=getattr(execution, "contacts", None),
            )
            note = "judged" if verdict is not None else "the judge gave no usable answer"
        except BudgetExceeded as exc:
            note, stopped = f"stopped: {exc}", str(exc)
        except SimpactError as exc:
            note = f"could not perceive the outcome: {exc}"
        calls += journal.stats.calls + journal.stats.resumed
        feedback = journal.stats.to_json()
        usage.append(feedback)
        seconds["feedback"] += time.perf_counter() - t
        done = (verdict is not None and verdict.success) or after_scene is None or bool(stopped)
        ident = None
        if cfg.identify and not done and k < cfg.max_attempts and after_scene is not None:
            t = time.perf_counter()
            ident = _identify(result, after_scene, cfg, memory, run)
            seconds["identification"] += time.perf_counter() - t
            rollouts += len(ident.tried) if ident is not None else 0
        attempts.append(
            Attempt(
                k, result, True, verdict, getattr(execution, "verdict", None), time.perf_counter() - t0, note, ident
            )
        )
        if run is not None:
            run.write_json(
                "attempt.json",
                {
                    "attempt": k,
                    "judge": verdict.to_json() if verdict else None,
                    "world_verdict": _verdict_json(getattr(execution, "verdict", None)),
                    "note": note,
                    "feedback_vlm": feedback,
                },
            )
        if done:
            break
        obs, scene = after_obs, after_scene  # the simulation is rebuilt from the new observation (and its roles)
        if cfg.identify:
            scene = memory.apply_identified(scene)  # the parameters fitted so far, over the remembered answers
    seconds["total"] = time.perf_counter() - t_all
    return ReplanResult(tuple(attempts), seconds, calls, rollouts, merge_vlm(*usage), stopped)


def _identify(
    result: PlanResult, observed: SceneSpec, cfg: ReplanConfig, memory: PerceptionMemory, run: RunDir | None
) -> Identification | None:
    """Compare the executed attempt's prediction with its perceived outcome and fit (``simpact.planning.identify``);
    the fit goes into ``memory``, the record into ``identification.json``. None when there is no prediction."""
    r = result.rollout
    if r is None or not r.ok:
        if run is not None:
            run.write_json("identification.json", {"reason": "the executed plan has no complete rollout to compare"})
        return None
    waypoints = result.waypoints_table or result.waypoints  # the rollout's (planning) frame, as simulated
    try:
        ident = identify(
            result.scene,
            waypoints,
            r,
            observed,
            cfg.identification,
            workers=cfg.planner.workers,
            start_method=cfg.planner.start_method,
        )
    except SimpactError as exc:  # a candidate scene the simulator refuses: the parameters stay as they were
        if run is not None:
            run.write_json("identification.json", {"reason": f"identification failed: {exc}"})
        return None
    memory.identify(ident.fitted)
    if run is not None:
        run.write_json("identification.json", ident.to_json())
    return ident


def _verdict_json(v: Any) -> Any:
    if v is None:
        return None
    return v.to_json() if hasattr(v, "to_json") else str(v)


def demo_summary(result: ReplanResult) -> dict[str, Any]:
    """The demo's JSON: success (the world's verdict when it has one, else the judge's), attempts, counts, seconds."""
    ws = result.world_success
    executed = [a for a in result.attempts if a.executed]
    last = executed[-1] if executed else None
    return {
        "success": bool(ws) if ws is not None else result.done,
        "judge_success": result.done,
        "attempts": len(result.attempts),
        "vlm_calls": result.vlm_calls,
        "vlm": result.vlm,
        "stopped": result.stopped,
        "rollouts": result.rollouts,
        "seconds": {k: round(v, 3) for k, v in result.seconds.items()},
        "verdict": _verdict_json(last.world_verdict) if last else None,
        "attempt_notes": [a.note for a in result.attempts],
        # only with ReplanConfig.identify, so the summary of a run without it is unchanged
        **(
            {
                "identification": [
                    a.identification.summary() if a.identification is not None else None for a in result.attempts
                ]
            }
            if any(a.identification is not None for a in result.attempts)
            else {}
        ),
    }
