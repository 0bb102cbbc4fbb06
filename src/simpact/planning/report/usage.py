"""The run's VLM use and time over every invocation, as the report's last section."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from simpact.planning.report.markup import e, table
from simpact.planning.report.rundata import RunView
from simpact.planning.report.totals import count_calls


def totals_section(run: RunView) -> str:
    calls = count_calls((c.role, c.reply, c.error) for p in run.plans for c in p.calls)
    rows = []
    for stage, u in calls.by_stage.items():
        rows.append(
            [
                e(stage),
                str(u.calls),
                str(u.failed),
                str(u.input_tokens),
                str(u.output_tokens),
                f"${u.cost_usd:.4f}" + (f" (+{u.unpriced} unpriced)" if u.unpriced else ""),
                f"{u.vlm_seconds:.2f}",
            ]
        )
    t = calls.total
    rows.append(
        [
            "<b>total</b>",
            f"<b>{t.calls}</b>",
            str(t.failed),
            str(t.input_tokens),
            str(t.output_tokens),
            f"<b>${t.cost_usd:.4f}</b>",
            f"{t.vlm_seconds:.2f}",
        ]
    )
    out = (
        "<p>Every call journaled in the run directory, whichever invocation made it"
        + (f"; {calls.estimated} with estimated tokens (the backend reported none)" if calls.estimated else "")
        + ".</p>"
        + table(
            [
                "stage",
                "VLM calls",
                "failed",
                "input tokens",
                "output tokens",
                "cost (USD)",
                "VLM seconds (sum of latencies)",
            ],
            rows,
        )
    )
    return out + _invocations(run)


def _invocations(run: RunView) -> str:
    inv = run.invocations
    if not inv:
        secs = (run.demo or {}).get("seconds") or ((run.plans[0].result or {}).get("seconds") if run.plans else None)
        if not secs:
            return "<p class='muted'>No timings (the run did not finish).</p>"
        reused = _reused(run)
        return (
            "<p>Wall time per stage of the <b>last invocation only</b> (timings.json; this run was written before "
            "invocations.jsonl recorded each one)."
            + reused
            + "</p>"
            + table(["stage", "seconds"], [[e(k), f"{float(v):.2f}"] for k, v in secs.items()])
        )
    stages: list[str] = []
    for i in inv:
        stages += [k for k in i.get("seconds", {}) if k not in stages]
    rows = []
    for n, i in enumerate(inv, 1):
        s = i.get("seconds", {})
        rows.append(
            [
                str(n),
                e(i.get("finished", "")),
                e(i.get("command", "")),
                str(i.get("new_calls", 0)),
                str(i.get("resumed_calls", 0)),
                e(_rollouts(i)),
            ]
            + [f"{float(s[k]):.2f}" if k in s else "" for k in stages]
        )
    total = {k: sum(float(i.get("seconds", {}).get(k, 0.0)) for i in inv) for k in stages}
    rows.append(
        [
            "<b>all</b>",
            "",
            "",
            str(sum(int(i.get("new_calls", 0)) for i in inv)),
            str(sum(int(i.get("resumed_calls", 0)) for i in inv)),
            "",
        ]
        + [f"<b>{v:.2f}</b>" for v in total.values()]
    )
    return (
        f"<p>{len(inv)} invocation(s) of this run; resumed ones answer finished calls and rollouts from the run "
        "directory. Wall seconds per stage:</p>"
        + table(
            ["#", "finished", "command", "new VLM calls", "answered from the run", "rollouts (reused)", *stages],
            rows,
            "wide",
        )
    )


def _rollouts(i: Mapping[str, Any]) -> str:
    n, r = i.get("rollouts", 0), i.get("resumed_rollouts")
    return f"{n}" + (f" ({r} reused)" if r else "")


def _reused(run: RunView) -> str:
    res = [p.result for p in run.plans if p.result]
    calls = sum(int(r.get("resumed_calls") or 0) for r in res)
    rolls = sum(int(r.get("resumed_rollouts") or 0) for r in res)
    if not (calls or rolls):
        return ""
    return f" That invocation answered {calls} call(s) and {rolls} rollout(s) from the run directory."
