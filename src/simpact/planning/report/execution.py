"""What an executed attempt did in the world: the simulated beside the real outcome, the judge's and the world's
verdicts as sentences and tables, and the demo's attempts."""

from __future__ import annotations

from collections.abc import Mapping

from simpact.planning.report import plots
from simpact.planning.report.images import Images
from simpact.planning.report.markup import captioned, e, figure, kv_table, table, verdict_sentence, world_sentence
from simpact.planning.report.rundata import AttemptView, RunView


# --- an executed attempt -----------------------------------------------------------------------------------------
def after_execution(a: AttemptView, images: Images) -> str:
    if not a.executed:
        note = (a.record or {}).get("note", "")
        return f"<p class='muted'>Not executed{': ' + e(note) if note else ''}.</p>"
    plan = a.plan
    chosen = next((s for s in plan.steps if s.index == plan.chosen_index), None)
    sim_shot = (
        chosen.rollout.screenshots[-1] if chosen is not None and chosen.rollout and chosen.rollout.screenshots else None
    )
    pair = (
        "<div class='shots'>"
        + captioned(
            images.tag(sim_shot, "simulated outcome", "wide"),
            "simulated: the executed plan's rollout after its last action",
        )
        + captioned(images.tag(a.after_rgb, "real outcome", "wide"), "real: observed after execution")
        + "</div>"
    )
    rec = a.record or {}
    sentences = verdict_sentence(rec.get("judge")).replace("The judge says", "On the real outcome the judge says", 1)
    sentences += world_sentence(rec.get("world_verdict"))
    if rec.get("note"):
        sentences += f"<p class='muted'>note: {e(rec['note'])}</p>"
    rows = []
    sim_end = chosen.rollout.states[-1] if chosen is not None and chosen.rollout else {}
    for n in plan.object_names():
        s, r = sim_end.get(n), (a.after or {}).get(n)
        if s is None and r is None:
            continue
        pos = lambda o: "—" if o is None else "(" + ", ".join(f"{100 * v:.1f}" for v in o.position_m) + ") cm"  # noqa: E731
        tilt = lambda o: "—" if o is None or o.tilt_deg is None else f"{o.tilt_deg:.1f} deg"  # noqa: E731
        gap = "—"
        if s is not None and r is not None:
            d = sum((x - y) ** 2 for x, y in zip(s.position_m, r.position_m)) ** 0.5
            gap = f"{100 * d:.1f} cm"
        rows.append([e(n), e(pos(s)), e(pos(r)), e(gap), e(tilt(s)), e(tilt(r))])
    compare = (
        table(["object", "simulated end", "real end (perceived)", "apart", "simulated tilt", "real tilt"], rows)
        if rows
        else ""
    )
    metrics = (rec.get("world_verdict") or {}).get("metrics") if isinstance(rec.get("world_verdict"), Mapping) else None
    return (
        pair
        + sentences
        + compare
        + (f"<h4>the world's measures</h4>{kv_table(metrics)}" if metrics else "")
        + figure(plots.sim_vs_real(a, plan.object_names()))
    )


def demo_section(run: RunView) -> str:
    d = run.demo
    if not d:
        return ""
    ok = "<b class='good'>success</b>" if d.get("success") else "<b class='bad'>failure</b>"
    n = d.get("attempts", len(run.attempts))
    judge = "success" if d.get("judge_success") else "failure"
    head = (
        f"<p>{e(d.get('world', ''))}:{e(d.get('task', ''))}, seed {e(d.get('seed', ''))}"
        + (f", seen moved by {e(d['move'])}" if d.get("move") else "")
        + f": {ok} after {e(n)} attempt(s); the judge's last word was {judge}.</p>"
    )
    if d.get("stopped"):
        head += f"<p class='bad'>Stopped early: {e(d['stopped'])}</p>"
    rows = []
    for a in run.attempts:
        rec = a.record or {}
        j, w = rec.get("judge"), rec.get("world_verdict")
        jtxt = "—" if not j else ("success" if j.get("success") else "failure") + f" ({float(j.get('score') or 0):.2f})"
        wtxt = (
            "—"
            if not isinstance(w, Mapping)
            else ("success" if w.get("success") else "failure") + f": {w.get('reason', '')}"
        )
        rows.append(
            [
                f"<a href='#{a.plan.root.name}'>{a.number}</a>",
                "yes" if a.executed else "no",
                e(jtxt),
                e(wtxt),
                e(rec.get("note", "")),
            ]
        )
    body = head + table(["attempt", "executed", "judge on the real outcome", "world", "note"], rows)
    if d.get("identification"):
        body += "<h4>identification</h4>" + "".join(kv_table(x) for x in d["identification"] if isinstance(x, Mapping))
    return body
