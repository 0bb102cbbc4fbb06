"""Algorithm 1 (Action Planning via Simulation-enabled VLM): sample K proposals, roll them out in parallel, then up to
K_max - K optimization iterations, each rolled out and judged, stopping at the first success.

``plan(observation, vlm=..., config=...)`` perceives the scene (unless one is given), runs the planner variant
named in the config (``simpact.planning.variants``) on a ``Session`` and returns a frozen ``PlanResult`` whose
plan ``Session.choose`` picked (``simpact.planning.session``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from simpact.core.frames import TableFrame
from simpact.core.observation import Observation
from simpact.core.scene import SceneSpec
from simpact.errors import BudgetExceeded, ConfigError, SimpactError
from simpact.perception.frame import check_frame, estimate_table_frame
from simpact.planning.config import PlannerConfig
from simpact.planning.context import perceived_labels, proposal_json
from simpact.planning.journal import Budget, JournaledBackend
from simpact.planning.memory import PerceptionMemory
from simpact.planning.results import PlanResult
from simpact.planning.rundir import RunDir
from simpact.planning.session import Session, perceive_scene
from simpact.planning.variants import get as get_variant
from simpact.vlm.protocol import VLMBackend


def plan(
    observation: Observation,
    vlm: VLMBackend | str | None = None,
    config: PlannerConfig | None = None,
    *,
    scene: SceneSpec | None = None,
    run_dir: str | Path | None = None,
    progress: Callable[[str], None] | None = None,
    perceived: Any = None,
    frame: TableFrame | None = None,
    memory: PerceptionMemory | None = None,
    budget: Budget | None = None,
) -> PlanResult:
    """Plan one action sequence for ``observation`` (Algorithm 1 or the configured variant).

    ``observation`` may be in any z-up world frame: the table frame is measured from its depth (or given as
    ``frame``, e.g. the first attempt's on a replan), the observation is moved into it, planned there, and the
    chosen waypoints come back in the world frame (``PlanResult.waypoints``). ``vlm`` is a backend or a spec
    ``"NAME[:MODEL]"`` for ``simpact.vlm.get`` (e.g. ``"offline"``, ``"gemini:gemini-3.8-flash"``) and defaults to
    the offline stand-in. ``scene`` (in the table frame) skips perception;
    ``perceived`` (a ``PerceivedScene``) does too and also gives the object roles for the context. With
    ``run_dir`` everything is written there as it goes, and a run interrupted there resumes without repeating
    finished calls or rollouts.

    VLM calls go through a ``JournaledBackend`` (``simpact.planning.journal``): independent calls run
    concurrently (``config.concurrency``), identical requests are asked once, and ``config.max_calls`` /
    ``config.max_cost_usd`` (or a ``budget`` shared with other runs) stop the run before a call would exceed
    them: the result then carries ``stopped`` and the best plan so far, and the run directory resumes. Perception's
    answers go into ``memory`` (a ``PerceptionMemory``, shared by a replanning loop) and come from it when known.
    """
    cfg = config or PlannerConfig()
    variant = get_variant(cfg.variant)
    vlm = resolve_backend(vlm)
    say = progress or (lambda msg: None)
    t_start = time.perf_counter()
    run = RunDir(run_dir, cfg.variant) if run_dir is not None else None
    journal = JournaledBackend(
        vlm, run, concurrency=cfg.concurrency, budget=budget or Budget(cfg.max_calls, cfg.max_cost_usd)
    )
    memory = memory if memory is not None else PerceptionMemory()
    if perceived is not None and scene is None:
        scene = perceived.scene
    t0 = time.perf_counter()
    labels: dict[str, Any] | None = None  # object roles and rope free ends from perception, for the context
    if perceived is not None:
        labels = perceived_labels(perceived)
    if run is not None:
        run.save_observation(observation)  # as given, in the world frame
        if frame is None and (saved := run.read_json("frame.json")) is not None:
            frame = TableFrame.from_json(saved)
    if frame is None:
        frame = estimate_table_frame(observation, vlm=journal if cfg.perceive_with_vlm else None)
    if run is not None and not (run.root / "frame.json").exists():
        run.write_json("frame.json", frame.to_json())
    world_observation, observation = observation, frame.observation_to_table(observation)
    check_frame(observation, frame)
    if run is not None:
        memory.load(run.root / "scene" / "answers.json")
        memory.load_objects(run.root / "scene" / "known_objects.json")
        if scene is None and (scene := run.load_scene()) is not None:
            labels = run.read_json("scene/labels.json")  # a resumed run rebuilds the very same context
    if scene is None:
        say("perceiving the scene")
        try:
            perceived = perceive_scene(observation, memory.wrap(journal) if cfg.perceive_with_vlm else None)
        except BudgetExceeded as exc:
            if run is not None:
                run.set_status("stopped", stopped=str(exc), vlm=journal.stats.to_json())
            raise
        if run is not None and len(memory):
            memory.save(run.root / "scene" / "answers.json")
        scene = perceived.scene
        labels = perceived_labels(perceived)
        if run is not None:
            run.save_scene(scene, extra=perceived.summary())
    elif run is not None and not (run.root / "scene" / "scene.json").exists():
        run.save_scene(scene, extra=perceived.summary() if perceived is not None else None)
    if run is not None and labels is not None and not (run.root / "scene" / "labels.json").exists():
        run.write_json("scene/labels.json", labels)
    memory.remember_objects(scene)  # the objects before this attempt's action, for perceiving its outcome
    if run is not None and memory.known:
        memory.save_objects(run.root / "scene" / "known_objects.json")
    t_perception = time.perf_counter() - t0
    session = Session(observation, scene, cfg, journal, run, labels)
    stopped: str | None = None
    try:
        variant.run(session, say)
    except BudgetExceeded as exc:  # every call started has finished and is journaled: the run resumes from here
        stopped = str(exc)
        say(stopped)
    finally:
        session.runner.close()
    index, reason = session.choose()
    if index is None and session.errors:
        reason = f"{reason}: {len(session.errors)} VLM call(s) failed, the first: {session.errors[0][:400]}"
    step = session.history[index] if index is not None else None
    total = time.perf_counter() - t_start
    by_role = journal.stats.wall_seconds_by_role()  # concurrent calls of a role counted once
    seconds = {
        "perception": t_perception,
        "sampling": by_role.get("sample", 0.0),
        "rollouts": session.runner.seconds,
        "optimization": by_role.get("optimize", 0.0) + by_role.get("select", 0.0),
        "judging": by_role.get("judge", 0.0) + by_role.get("verify", 0.0),
    }
    seconds["overhead"] = max(0.0, total - sum(seconds.values()))
    seconds["total"] = total
    tokens = {
        "input": journal.stats.input_tokens,
        "output": journal.stats.output_tokens,
        "by_role": dict(journal.stats.tokens_by_role or {}),
    }
    success = bool(step is not None and step.verdict is not None and step.verdict.success)
    waypoints_table = step.waypoints if step else ()
    waypoints = frame.waypoints_to_world(waypoints_table)
    for w in waypoints:  # the planning box lies inside the world's; a waypoint outside it is a bug, never sent
        if (why := world_observation.workspace.violation(w.pose.position)) is not None:
            raise SimpactError(f"a planned waypoint maps outside the world's workspace ({why}); nothing was sent")
    result = PlanResult(
        variant=cfg.variant,
        instruction=observation.instruction,
        success=success,
        proposal=step.proposal if step else None,
        waypoints=waypoints,
        rollout=step.rollout if step else None,
        verdict=step.verdict if step else None,
        chosen_index=index,
        history=tuple(session.history),
        scene=scene,
        seconds=seconds,
        tokens=tokens,
        vlm_calls=journal.stats.calls + journal.stats.resumed,
        rollouts=session.runner.count + session.runner.resumed,
        resumed_calls=journal.stats.resumed,
        resumed_rollouts=session.runner.resumed,
        reason=reason,
        run_dir=str(run.root) if run is not None else None,
        context=session.context,
        frame=frame,
        waypoints_table=waypoints_table,
        vlm=journal.stats.to_json(),
        stopped=stopped,
    )
    if run is not None:
        run.write_json(
            "plan.json",
            {
                "proposal": proposal_json(result.proposal) if result.proposal else None,
                "waypoints": [w.to_context() for w in result.waypoints],
                "waypoints_table": [w.to_context() for w in waypoints_table],
                "frame": frame.to_json(),
                "chosen_index": index,
                "reason": reason,
            },
        )
        run.write_json(
            "result.json", {**result.to_json(), "errors": session.errors[:200], "config": cfg.model_dump(mode="json")}
        )
        run.write_json("timings.json", result.summary()["seconds"])
        run.set_status("stopped" if stopped else "done", vlm=result.vlm, stopped=stopped)
    return result


def resolve_backend(vlm: VLMBackend | str | None) -> VLMBackend:
    """A backend from a backend, a ``"NAME[:MODEL]"`` spec, or None (the offline stand-in); anything else is a
    ConfigError naming the two accepted forms."""
    from simpact.vlm.registry import default_backend, get

    if vlm is None:
        return default_backend()
    if isinstance(vlm, str):
        return get(vlm)
    if not isinstance(vlm, VLMBackend):
        raise ConfigError(
            f"vlm must be a backend (with name, model and complete(request)) or a spec such as "
            f"'offline' or 'gemini:MODEL', got {type(vlm).__name__}"
        )
    return vlm
