"""Each planning run's proposals: the table that compares them, the chosen plan beside its parent in the
paper's action vocabulary, and every proposal with its actions, verdict and rollout screenshots."""

from __future__ import annotations

from collections.abc import Sequence

from simpact.planning.report.images import Images
from simpact.planning.report.markup import captioned, e, shorten, table, verdict_sentence
from simpact.planning.report.outcome import Column, State, columns
from simpact.planning.report.rundata import PlanView, StepView
from simpact.planning.report.vocabulary import DiffRow, PaperAction, diff, is_translated, paper_actions, parent_of


def origin(step: StepView, plan: PlanView) -> str:
    """How a proposal came about: sampled, random, CEM, or optimized (and whether it was the K_max-th)."""
    if step.stage == "optimize":
        text = f"optimized, iteration {step.iteration}"
        if plan.k_max is not None and step.index == plan.k_max - 1:
            text += " (the K_max-th)"
        return text
    if step.stage == "cem":
        return f"CEM sample, iteration {step.iteration}"
    return {"sample": "sampled", "gaussian": "random (Gaussian)"}.get(step.stage, step.stage)


def _variant(plan: PlanView) -> str:
    return str((plan.result or {}).get("variant") or "")


# --- the summary table ----------------------------------------------------------------------------------------
def _verdict_cell(step: StepView, plan: PlanView) -> str:
    if step.error:
        return f"<span class='bad'>error</span>: {e(shorten(step.error, 120))}"
    v = step.verdict
    if not v:
        return "<span class='muted'>not judged</span>" + (
            " (Algorithm 1 judges optimized proposals)"
            if step.stage == "sample" and _variant(plan) == "simpact"
            else ""
        )
    mark = "<span class='good'>success</span>" if v.get("success") else "<span class='bad'>failure</span>"
    score = v.get("score")
    sc = f" {float(score):.2f}" if isinstance(score, (int, float)) else ""
    why = e(shorten(str(v.get("reasoning", "")), 140))
    return f"{mark}{sc} <span class='muted'>({e(v.get('source', 'judge'))})</span><br><small>{why}</small>"


def _cell(c: Column, state: State) -> str:
    text = e(c.cell(state))
    return f"<span class='nw'>{text}</span>" if c.nowrap and text else text


def summary_table(plan: PlanView, executed: bool) -> str:
    """One row per proposal (and one for the start): origin, the simulated end state's columns, verdict and
    score, and which one was chosen or executed."""
    if not plan.steps:
        return "<p class='muted'>No proposals (the run did not get as far as sampling).</p>"
    ends = [s.rollout.states[-1] for s in plan.steps if s.rollout is not None]
    cols = columns(plan.object_names(), [plan.start, *ends])
    start = [_cell(c, plan.start) for c in cols]
    rows = [["start", "<span class='muted'>the scene, before any action</span>", *start, "", ""]]
    for s in plan.steps:
        chosen = s.index == plan.chosen_index
        mark = ("<b>executed</b>" if executed else "<b>chosen</b> (planned only)") if chosen else ""
        if s.rollout is None:
            cells = (["<span class='muted'>not simulated</span>"] + [""] * (len(cols) - 1)) if cols else []
        else:
            cells = [_cell(c, s.rollout.states[-1]) for c in cols]
            if not s.rollout.ok and cells:
                cells[0] = f"<span class='bad'>rollout failed</span> {cells[0]}"
        link = f"<a href='#{anchor(plan, s)}'>#{s.index}</a>"
        rows.append([link, e(origin(s, plan)), *cells, _verdict_cell(s, plan), mark])
    heads = ["#", "origin", *(e(c.header).replace("_", "_<wbr>") for c in cols), "verdict, score", ""]
    return "<p class='muted'>The simulated end state of every proposal (table frame: z = 0 on the table).</p>" + table(
        heads, rows, "summary"
    )


def anchor(plan: PlanView, s: StepView) -> str:
    return f"{plan.root.name}-p{s.index}"


# --- the chosen plan beside its parent -----------------------------------------------------------------------
def _action_cell(a: PaperAction | None, marked: Sequence[str] = ()) -> str:
    if a is None:
        return "<span class='muted'>—</span>"
    args = []
    for k, v in a.params.items():
        text = e(f"{k}={v:+.3f}")
        args.append(f"<mark>{text}</mark>" if k in marked else text)
    words = f"<br><small class='muted'>optimizer: {e(a.words)}</small>" if a.words else ""
    return f"<code>{e(a.type)}</code>({', '.join(args)}){words}"


def _change(k: str, v: float) -> str:
    if k in ("delta_roll", "delta_pitch", "delta_yaw"):
        return f"{k.replace('delta_', 'd')} {v * 57.29578:+.1f} deg"
    return f"{k.replace('delta_', 'd')} {100 * v:+.1f} cm"


def _diff_row(i: int, r: DiffRow) -> list[str]:
    if r.kind == "same":
        what = "<span class='muted'>kept</span>"
    elif r.kind == "changed":
        bits = [_change(k, v) for k, v in r.changes.items()]
        if r.parent is not None and r.chosen is not None and r.parent.type != r.chosen.type:
            bits.insert(0, f"{r.parent.type} became {r.chosen.type}")
        what = "<b>changed</b>: " + e(", ".join(bits))
    else:
        what = f"<b>{r.kind}</b>"
    marked: list[str] = list(r.changes)
    if r.chosen is not None and r.parent is not None and r.chosen.type != r.parent.type:
        marked = list(r.chosen.params)
    return [str(i), _action_cell(r.parent), _action_cell(r.chosen, marked), what]


def chosen_vs_parent(plan: PlanView) -> str:
    chosen = next((s for s in plan.steps if s.index == plan.chosen_index), None)
    if chosen is None:
        reason = (plan.result or {}).get("reason", "the run did not finish")
        return f"<p class='muted'>No plan was chosen ({e(reason)}).</p>"
    found = parent_of(chosen, plan.steps)
    if found is None:
        acts = paper_actions(chosen.actions)
        return (
            f"<p>The chosen plan is #{chosen.index} ({e(origin(chosen, plan))})"
            + (", translated into the paper's actions:" if is_translated(chosen.actions) else ":")
            + "</p>"
            + table(["step", "action"], [[str(i + 1), _action_cell(a)] for i, a in enumerate(acts)])
        )
    parent, dist = found
    rows = diff(paper_actions(parent.actions), paper_actions(chosen.actions))
    n_changed = sum(r.kind != "same" for r in rows)
    return (
        f"<p>The chosen plan #{chosen.index} ({e(origin(chosen, plan))}) in the paper's action vocabulary, beside "
        f"its parent #{parent.index} ({e(origin(parent, plan))}): the earlier proposal closest to it by waypoints "
        f"(mean {dist * 100:.1f} cm apart; the run directory does not record which sample the optimizer started "
        f"from). {n_changed} of {len(rows)} actions differ by 1 mm (or 1 mrad) or more; changed parameters are "
        "marked.</p>"
        + table(
            ["step", f"parent #{parent.index}", f"chosen #{chosen.index}", "difference"],
            [_diff_row(i, r) for i, r in enumerate(rows, 1)],
            "diff",
        )
    )


# --- proposals ---------------------------------------------------------------------------------------------------
def _actions_table(step: StepView) -> str:
    acts = step.actions
    if not acts:
        return "<p class='muted'>no actions</p>"
    translated = is_translated(acts)
    rows = []
    for a, p in zip(acts, paper_actions(acts), strict=True):
        row = [_action_cell(p)] + ([e(p.words or "")] if translated else []) + [e(a.get("reasoning", ""))]
        rows.append(row)
    head = (
        ["action" + (" (paper vocabulary)" if translated else "")]
        + (["as the optimizer wrote it"] if translated else [])
        + ["reasoning"]
    )
    return table(head, rows)


MAX_STRIPS = 24  # proposals whose every screenshot is inlined; the others show their last (a CEM run has 240)


def _rollout(step: StepView, images: Images, strip: bool) -> str:
    r = step.rollout
    if r is None:
        return ""
    shots = (
        list(enumerate(r.screenshots)) if strip or images.link_base is not None else list(enumerate(r.screenshots))[-1:]
    )
    figs = []
    for i, p in shots:
        n = i if r.has_initial_shot else i + 1
        cap = "start" if n == 0 else f"after action {n}"
        figs.append(captioned(images.tag(p, f"{r.rel} {cap}", "shot"), cap))
    anim = ""
    if r.animation is not None:
        anim = captioned(images.tag(r.animation, f"{r.rel} animation", "shot"), "animation")
    elif len(shots) > 1:
        anim = captioned("<div class='anim' title='flip-book of the screenshots'></div>", "flip-book")
    status = "ran to the end" if r.ok else f"failed: {r.failure}"
    more = "" if len(shots) == len(r.screenshots) else " (its last screenshot only: `--link-images` shows every one)"
    return (
        f"<p class='muted'>rollout {e(r.rel)}: {e(status)}{more}</p><div class='shots flip'>{''.join(figs)}{anim}</div>"
    )


def _strips(plan: PlanView) -> set[int]:
    """The proposals shown with every screenshot: the chosen, the judged and the optimized first, then the rest in
    order, ``MAX_STRIPS`` in all."""
    first = [
        s.index for s in plan.steps if s.index == plan.chosen_index or s.verdict is not None or s.stage == "optimize"
    ]
    rest = [s.index for s in plan.steps if s.index not in set(first)]
    return set((first + rest)[:MAX_STRIPS])


def proposals(plan: PlanView, images: Images) -> str:
    strips = _strips(plan)
    out = []
    for s in plan.steps:
        v = s.verdict
        cls = "none" if not v else ("ok" if v.get("success") else "bad")
        if s.error:
            cls = "bad"
        chosen = s.index == plan.chosen_index
        desc = str((s.proposal or {}).get("description", ""))
        out.append(
            f"<div class='step {cls}{' chosen' if chosen else ''}' id='{anchor(plan, s)}'>"
            f"<h4>#{s.index} <span class='tag'>{e(origin(s, plan))}</span>"
            + ("<span class='tag'>chosen</span>" if chosen else "")
            + "</h4>"
            f"<p>{e(desc)}</p>{_actions_table(s)}"
            + (f"<p class='bad'>error: {e(s.error)}</p>" if s.error else "")
            + verdict_sentence(v, s.stage, _variant(plan))
            + _rollout(s, images, s.index in strips)
            + "</div>"
        )
    return "".join(out)
