"""Synthetic run directories and records for the bench's tests: what the replanning loop writes, by hand."""

from __future__ import annotations

import json
from pathlib import Path

from simpact.bench.spec import BenchConfig, parse_methods


def write_trial(
    bench: Path,
    task: str,
    method: str,
    seed: int,
    attempts: list[dict],
    *,
    error: dict | None = None,
    notes: list[str] | None = None,
    calls: list[dict] | None = None,
    vlm: str = "offline",
) -> Path:
    """A finished trial's run directory. Each attempt: ``sim`` (the planner's judged success on its rollout,
    None for no result.json), ``world`` (the world's verdict, None for a world without one, "skip" for an
    attempt never executed), ``note``."""
    spec = BenchConfig(tasks=(task,), methods=parse_methods(method), seeds=(seed,), vlm=vlm).trial_specs(
        {"simpact": "0.1.0", "git": {"revision": "abc", "dirty": False}}
    )[0]
    root = bench / spec.run_dir
    root.mkdir(parents=True)
    (root / "trial.json").write_text(
        json.dumps(
            {
                "trial": spec.trial_id,
                "config_hash": spec.config_hash(),
                "spec": spec.model_dump(mode="json"),
                "sessions": ["t0"],
            }
        )
    )
    for i, a in enumerate(attempts, 1):
        d = root / f"attempt_{i}"
        (d / "calls").mkdir(parents=True)
        if a.get("sim") is not None:
            (d / "result.json").write_text(
                json.dumps(
                    {
                        "success": a["sim"],
                        "verdict": {
                            "success": a["sim"],
                            "source": a.get("source", "judge"),
                            "score": 1.0,
                            "reasoning": "",
                        },
                    }
                )
            )
        if a.get("world") != "skip":
            wv = None if a.get("world") is None else {"success": a["world"], "reason": "", "metrics": {}}
            (d / "attempt.json").write_text(
                json.dumps(
                    {
                        "attempt": i,
                        "judge": {"success": a.get("judge", False)},
                        "world_verdict": wv,
                        "note": a.get("note", "judged"),
                    }
                )
            )
    for j, c in enumerate(calls or []):
        d = root / "attempt_1" / "calls" / f"{j:04d}_sample"
        d.mkdir(parents=True)
        (d / ("error.json" if c.get("error") else "reply.json")).write_text(json.dumps(c))
    (root / "outcome.json").write_text(
        json.dumps(
            {
                "seconds": {
                    "perception": 2.0,
                    "sampling": 1.0,
                    "rollouts": 3.0,
                    "optimization": 0.5,
                    "judging": 0.25,
                    "feedback": 0.25,
                    "execution": 1.0,
                    "overhead": 0.1,
                    "total": 8.0,
                },
                "wall_s": 9.0,
                "attempt_notes": notes or [a.get("note", "judged") for a in attempts],
                "error": error,
            }
        )
    )
    return root
