"""One trial (observe, perceive, plan, execute, judge, replan) in its own run directory, and its record.

A trial's run directory is the replanning loop's (``attempt_N/``, see ``simpact.planning.replan``) plus two
files of the harness's own:

    trial.json     the trial's spec (world, task, method, seed, backend, the full planner configuration), its
                   configuration hash, the provenance (package version, git revision) and when each session began
    outcome.json   written last, when the trial ends: the loop's stage seconds, wall time, attempt notes, and the
                   error if it raised; a directory without it is unfinished and resumes

The record of a trial (one line of ``results.jsonl``) is always derived from the run directory alone
(``record_from_run_dir``), live and in ``simpact bench --recompute``, so both give the same record.
"""

from __future__ import annotations

import json
import os
import re
import time
import traceback
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from simpact.bench.spec import TrialSpec
from simpact.bench.truth import perception_check
from simpact.core.io import atomic_write, read_json
from simpact.errors import ConfigError

# The paper's computation-time rows, then the loop's seconds that make each one (``plan_and_execute``).
TIME_ROWS: dict[str, tuple[str, ...]] = {
    "construction": ("perception",),  # building the simulation: perception and the physics questions Q1-Q5
    "sampling": ("sampling",),
    "rollout": ("rollouts",),
    "optimization": ("optimization",),
    "judging": ("judging", "feedback"),  # the judge on rollouts, and on the real outcome (re-perception included)
    "execution": ("execution",),
}
# The paper's categories, with execution split by the world's ground truth where it has one (simpact.bench.truth).
FAILURES = ("perception", "planning", "execution", "sim-world disagreement")
OTHER_OUTCOMES = ("world fault", "stopped", "error")  # outside them: a world's fault, a budget's stop, a raise
_DIVERGED = re.compile(r"diverge", re.I)


def _write(path: Path, obj: Any) -> None:
    from simpact.vlm.policy import redact

    atomic_write(path, redact(json.dumps(obj, indent=1, sort_keys=True, default=str)))


def is_finished(run_dir: str | Path) -> bool:
    return (Path(run_dir) / "outcome.json").is_file()


def run_trial(spec: TrialSpec, bench_dir: str | Path) -> dict[str, Any]:
    """Run ``spec`` in ``bench_dir/spec.run_dir`` (resuming what a killed session left there) and return its
    record. Nothing a trial raises escapes: it is recorded with its error. A directory that holds another
    configuration is refused (``ConfigError``) before anything runs."""
    root = Path(bench_dir) / spec.run_dir
    with _locked(root):  # a trial still running from a killed bench's orphan is waited for, never run twice
        _start(spec, root)
        if not is_finished(root):
            _execute(spec, root)
    return record_from_run_dir(root, bench_dir)


@contextmanager
def _locked(root: Path) -> Iterator[None]:
    import fcntl

    root.mkdir(parents=True, exist_ok=True)
    with open(root / ".lock", "w") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _start(spec: TrialSpec, root: Path) -> None:
    meta = read_json(root / "trial.json")
    h = spec.config_hash()
    if meta is not None and meta.get("config_hash") != h:
        raise ConfigError(
            f"{root} holds trial {meta.get('trial')!r} of another configuration; use another --out "
            "or remove that directory"
        )
    if meta is None:
        meta = {"trial": spec.trial_id, "config_hash": h, "spec": spec.model_dump(mode="json"), "sessions": []}
    if not is_finished(root):
        meta["sessions"].append(time.strftime("%Y-%m-%dT%H:%M:%S"))
        _write(root / "trial.json", meta)


def _execute(spec: TrialSpec, root: Path) -> None:
    from simpact.bench.truth import record_truth
    from simpact.bench.worlds import trial_world
    from simpact.planning.config import PlannerConfig
    from simpact.planning.replan import ReplanConfig, demo_summary, plan_and_execute
    from simpact.vlm.registry import get as get_backend

    t0 = time.perf_counter()
    seconds: dict[str, float] = {}
    notes: list[str] = []
    error = None
    try:
        config = ReplanConfig(max_attempts=spec.max_attempts, planner=PlannerConfig(**spec.planner))
        backend = get_backend(spec.vlm, **trial_vlm_options(spec))
        if spec.record:  # replayable: --vlm replay --vlm-option transcript=runs/{world}/{task}/{method}/seed_{seed}/...
            from simpact.vlm.backends.replay import RecordingBackend

            backend = RecordingBackend(backend, root / TRANSCRIPT)
        with trial_world(spec) as world:
            if not spec.move:  # the truth is in the world's frame; a moved frame's perception is not checked
                record_truth(world, root)
            result = plan_and_execute(world, backend, config, run_dir=root)
        summary = demo_summary(result)
        seconds, notes = dict(result.seconds), list(summary["attempt_notes"])
    except Exception as exc:  # noqa: BLE001 - a trial that raises is a record, never the end of the bench
        error = {
            "type": type(exc).__name__,
            "message": str(exc)[:2000],
            "traceback": traceback.format_exc(limit=12)[-4000:],
        }
    _write(
        root / "outcome.json",
        {
            "seconds": {k: round(v, 4) for k, v in seconds.items()},
            "wall_s": round(time.perf_counter() - t0, 3),
            "attempt_notes": notes,
            "error": error,
            "finished": time.strftime("%Y-%m-%dT%H:%M:%S"),
        },
    )


TRANSCRIPT = "transcript.jsonl"  # in the trial's run directory, with --record


def trial_vlm_options(spec: TrialSpec) -> dict[str, Any]:
    """The backend options with ``{world}``, ``{task}``, ``{method}`` and ``{seed}`` in text values replaced by
    the trial's (one replay transcript per trial: ``transcript=fixtures/{task}_{seed}.jsonl``)."""
    fields = {"{world}": spec.world, "{task}": spec.task, "{method}": spec.method.slug, "{seed}": str(spec.seed)}
    out = {}
    for k, v in spec.vlm_options.items():
        if isinstance(v, str):
            for a, b in fields.items():
                v = v.replace(a, b)
        out[k] = v
    return out


def error_record(spec: TrialSpec, bench_dir: str | Path, error: BaseException) -> dict[str, Any]:
    """Record a trial that could not even be started or whose process died (the executor's view of it)."""
    root = Path(bench_dir) / spec.run_dir
    if not is_finished(root):
        if read_json(root / "trial.json") is None:
            _write(
                root / "trial.json",
                {
                    "trial": spec.trial_id,
                    "config_hash": spec.config_hash(),
                    "spec": spec.model_dump(mode="json"),
                    "sessions": [],
                },
            )
        _write(
            root / "outcome.json",
            {
                "seconds": {},
                "wall_s": 0.0,
                "attempt_notes": [],
                "error": {"type": type(error).__name__, "message": str(error)[:2000], "traceback": ""},
                "finished": time.strftime("%Y-%m-%dT%H:%M:%S"),
            },
        )
    return record_from_run_dir(root, bench_dir)


# --- the record, from the run directory alone -------------------------------------------------------------
def _attempts(root: Path) -> list[Path]:
    return sorted(
        (p for p in root.glob("attempt_*") if p.is_dir() and p.name.split("_")[-1].isdigit()),
        key=lambda p: int(p.name.split("_")[-1]),
    )


def _vlm_use(root: Path) -> dict[str, Any]:
    """Calls answered and failed, tokens and cost, summed over every journaled call of the trial (each call is
    counted once, also when a resumed session answered it from the journal)."""
    calls = failed = tin = tout = 0
    cost, estimated, models = None, False, set()
    for d in root.glob("attempt_*/calls/*"):
        reply = read_json(d / "reply.json") if (d / "reply.json").is_file() else None
        if reply is None:
            failed += (d / "error.json").is_file()
            continue
        calls += 1
        tin += int(reply.get("input_tokens") or 0)
        tout += int(reply.get("output_tokens") or 0)
        estimated |= bool(reply.get("tokens_estimated"))
        if reply.get("cost_usd") is not None:
            cost = (cost or 0.0) + float(reply["cost_usd"])
        if reply.get("model"):
            models.add(str(reply["model"]))
    return {
        "calls": calls,
        "failed_calls": failed,
        "input_tokens": tin,
        "output_tokens": tout,
        "tokens_estimated": estimated,
        "cost_usd": None if cost is None else round(cost, 6),
        "models": sorted(models),
    }


def _seconds(outcome: dict) -> dict[str, float]:
    loop = outcome.get("seconds") or {}
    out = {row: round(sum(float(loop.get(k, 0.0)) for k in keys), 3) for row, keys in TIME_ROWS.items()}
    wall = float(outcome.get("wall_s") or loop.get("total") or 0.0)
    out["overhead"] = round(max(0.0, wall - sum(out.values())), 3)  # world setup, observing, the planner's own
    out["total"] = round(wall, 3)
    return out


def _failure(
    success: bool,
    error: dict | None,
    executed: list[dict],
    planned_any: bool,
    notes: list[str],
    perception: dict | None = None,
) -> str | None:
    """The failure category from the records: perception (no scene could be built; or, where the world's ground
    truth was recorded, the perceived objects were off and the plan that simulation judged successful failed in
    the world), planning (no plan the planner's own simulation judged successful), execution (the world could not
    carry the plan out: a waypoint refused, an unreachable pose, a robot error), sim-world disagreement (judged
    successful in a simulation of a scene perceived well enough, failed in the world; without ground truth every
    such trial counts here); outside them a world whose own simulation diverged, a budget that stopped the run,
    and a trial that raised."""
    if success:
        return None
    if error is not None:
        return "perception" if error.get("type") == "PerceptionError" else "error"
    if any(str(n).startswith("stopped") for n in notes):
        return "stopped"
    if not executed:
        return "planning" if planned_any else "perception"
    last = executed[-1]
    if last["fault"]:
        return "world fault" if _DIVERGED.search(str(last.get("note", ""))) else "execution"
    if not last["sim"]:
        return "planning"
    return "perception" if perception is not None and perception.get("off") else "sim-world disagreement"


def record_from_run_dir(root: str | Path, bench_dir: str | Path | None = None) -> dict[str, Any]:
    """A finished trial's record: what ran (spec, provenance), whether it succeeded (the world's verdict, else
    the judge's), the failure category, per executed attempt the simulated vs the world's outcome, the stage
    seconds in the paper's rows, and the VLM's calls, tokens and cost."""
    root = Path(root)
    meta = read_json(root / "trial.json")
    outcome = read_json(root / "outcome.json")
    if meta is None or outcome is None:
        raise ConfigError(f"{root} is not a finished trial (trial.json and outcome.json expected)")
    spec = meta["spec"]
    executed, planned_any, results = [], False, []
    for a in _attempts(root):
        res = read_json(a / "result.json")
        att = read_json(a / "attempt.json")
        planned_any |= res is not None
        if res is not None:
            results.append(res)
        if att is None:
            continue
        verdict = (res or {}).get("verdict") or {}
        sim = bool(res.get("success")) if res is not None and verdict.get("source") in ("judge", "rollout") else None
        wv = att.get("world_verdict")
        executed.append(
            {
                "attempt": att.get("attempt"),
                "sim": sim,
                "world": None if not isinstance(wv, dict) or wv.get("success") is None else bool(wv["success"]),
                "judge": None if att.get("judge") is None else bool(att["judge"].get("success")),
                "fault": str(att.get("note", "")).startswith("execution failed"),
                "note": str(att.get("note", "")),
                "verdict": wv,
            }
        )
    last = executed[-1] if executed else None
    if last is None:
        success, judge_success = False, False
    else:
        judge_success = bool(last["judge"])
        success = last["world"] if last["world"] is not None else judge_success
    error = outcome.get("error")
    check = perception_check(root)
    rel = os.path.relpath(root, bench_dir) if bench_dir is not None else str(root)
    return {
        "trial": meta["trial"],
        "world": spec["world"],
        "task": spec["task"],
        "method": _label(spec["method"]),
        "variant": spec["method"]["variant"],
        "method_spec": spec["method"],
        "seed": spec["seed"],
        "success": bool(success) and error is None,
        "judge_success": judge_success,
        "verdict": last["verdict"] if last else None,
        "failure": _failure(
            bool(success) and error is None,
            error,
            executed,
            planned_any,
            outcome.get("attempt_notes") or [],
            check,
        ),
        "perception_check": check,
        "attempts": len(_attempts(root)),
        "attempt_notes": outcome.get("attempt_notes") or [],
        "sim_vs_world": [{k: e[k] for k in ("attempt", "sim", "world")} for e in executed],
        "rollouts": sum(1 for _ in root.glob("attempt_*/rollouts/*/key.txt")),
        "seconds": _seconds(outcome),
        "vlm": {"backend": spec["vlm"], **_vlm_use(root)},
        "error": None if error is None else {"type": error.get("type"), "message": error.get("message")},
        "sessions": len(meta.get("sessions") or []),
        "run_dir": rel,
        "provenance": spec.get("provenance") or {},
        "config": {
            "planner": spec["planner"],
            "max_attempts": spec["max_attempts"],
            "vlm_options": spec.get("vlm_options") or {},
            "world_options": spec.get("world_options") or {},
            "move": spec.get("move"),
        },
    }


def _label(method: dict) -> str:
    from simpact.bench.spec import MethodSpec

    return MethodSpec(**method).label
