"""Totals over a whole run, every invocation of a resumed run included.

Calls, tokens, cost and VLM seconds come from the journaled calls themselves (``calls/*/reply.json``, in every
attempt), which a resume never rewrites: they are the run's, however many invocations it took. The wall time per
stage is each invocation's own (a resumed invocation answers finished calls and rollouts from the directory in
next to no time), so every command that plans appends one line to ``invocations.jsonl`` and the report adds
them up; a run written before that log existed shows its last invocation's ``timings.json``, labelled as such.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from simpact.planning.journal import STAGES, stage_of

INVOCATIONS = "invocations.jsonl"


@dataclass
class StageUse:
    calls: int = 0
    failed: int = 0
    input_tokens: int = 0
    output_tokens: int = 0
    cost_usd: float = 0.0
    unpriced: int = 0
    vlm_seconds: float = 0.0


@dataclass
class CallTotals:
    """VLM use per stage over every journaled call of a run."""

    by_stage: dict[str, StageUse] = field(default_factory=lambda: {s: StageUse() for s in STAGES})
    estimated: int = 0

    @property
    def total(self) -> StageUse:
        t = StageUse()
        for u in self.by_stage.values():
            t.calls += u.calls
            t.failed += u.failed
            t.input_tokens += u.input_tokens
            t.output_tokens += u.output_tokens
            t.cost_usd += u.cost_usd
            t.unpriced += u.unpriced
            t.vlm_seconds += u.vlm_seconds
        return t

    def to_json(self) -> dict[str, Any]:
        t = self.total
        return {
            "calls": t.calls,
            "failed_calls": t.failed,
            "input_tokens": t.input_tokens,
            "output_tokens": t.output_tokens,
            "cost_usd": round(t.cost_usd, 6),
        }


def count_calls(call_dirs: Iterable[tuple[str, Mapping[str, Any] | None, Mapping[str, Any] | None]]) -> CallTotals:
    """``(role, reply.json, error.json)`` of each call -> totals per stage."""
    out = CallTotals()
    for role, reply, error in call_dirs:
        u = out.by_stage.setdefault(stage_of(role), StageUse())
        if reply is None:
            u.failed += int(error is not None)
            continue
        u.calls += 1
        u.input_tokens += int(reply.get("input_tokens") or 0)
        u.output_tokens += int(reply.get("output_tokens") or 0)
        cost = reply.get("cost_usd", 0.0)
        if cost is None:
            u.unpriced += 1
        else:
            u.cost_usd += float(cost)
        u.vlm_seconds += float(reply.get("latency_s") or 0.0)
        out.estimated += int(bool(reply.get("tokens_estimated")))
    return out


def run_call_totals(run_dir: str | Path) -> CallTotals:
    """Totals of every call journaled under ``run_dir`` (its own calls and each attempt's)."""
    root = Path(run_dir)

    def read(p: Path) -> Any:
        try:
            return json.loads(p.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None

    dirs = sorted(root.glob("calls/[0-9]*_*")) + sorted(root.glob("attempt_*/calls/[0-9]*_*"))
    return count_calls(
        (
            (read(d / "request.json") or {}).get("role") or d.name.split("_", 1)[1],
            read(d / "reply.json"),
            read(d / "error.json"),
        )
        for d in dirs
    )


def record_invocation(run_dir: str | Path, command: str, summary: Mapping[str, Any]) -> None:
    """Append this invocation's seconds per stage, VLM use (new, resumed and repeated calls) and rollouts to
    ``run_dir/invocations.jsonl``; ``summary`` is ``PlanResult.summary()`` or ``demo_summary``."""
    vlm = summary.get("vlm") or {}
    line = {
        "finished": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "command": command,
        "seconds": {k: round(float(v), 4) for k, v in (summary.get("seconds") or {}).items()},
        "new_calls": int(vlm.get("calls", 0) or 0),
        "resumed_calls": int(vlm.get("resumed", 0) or 0),
        "repeated_calls": int(vlm.get("deduplicated", 0) or 0),
        "rollouts": int(summary.get("rollouts", 0) or 0),
        "resumed_rollouts": summary.get("resumed_rollouts"),
        "cost_usd": round(float(vlm.get("cost_usd", 0.0) or 0.0), 6),
    }
    root = Path(run_dir)
    root.mkdir(parents=True, exist_ok=True)
    with (root / INVOCATIONS).open("a", encoding="utf-8") as f:
        f.write(json.dumps(line) + "\n")


def read_invocations(run_dir: str | Path) -> list[dict[str, Any]]:
    """The lines of ``invocations.jsonl`` (a line cut short by a kill is skipped)."""
    p = Path(run_dir) / INVOCATIONS
    out = []
    for line in p.read_text(encoding="utf-8").splitlines() if p.is_file() else []:
        try:
            out.append(json.loads(line))
        except ValueError:
            continue
    return out


def resumed_sentence(summary: Mapping[str, Any], totals: CallTotals) -> str:
    """What this invocation asked and what it reused, against the run's own total: the CLI's summary line."""
    vlm = summary.get("vlm") or {}
    new, resumed = int(vlm.get("calls", 0) or 0), int(vlm.get("resumed", 0) or 0)
    t = totals.total
    cost = f"${t.cost_usd:.4f}" + (f", {t.unpriced} unpriced" if t.unpriced else "")
    if resumed == 0 and new == t.calls:
        return f"{t.calls} VLM calls ({cost})"
    return f"{t.calls} VLM calls in the run ({cost}): {new} made now, {resumed} answered from the run directory" + (
        f", {t.calls - new - resumed} not needed this time" if t.calls - new - resumed > 0 else ""
    )
