"""The report page of a run directory (``render``), assembled from its sections."""

from __future__ import annotations

from simpact.errors import MissingDependencyError
from simpact.planning.report import plots
from simpact.planning.report.calls import calls_section
from simpact.planning.report.execution import after_execution, demo_section
from simpact.planning.report.images import Images
from simpact.planning.report.markup import captioned, e, figure
from simpact.planning.report.proposals import chosen_vs_parent, proposals, summary_table
from simpact.planning.report.rundata import AttemptView, PlanView, RunView
from simpact.planning.report.style import CSS, SCRIPT
from simpact.planning.report.usage import totals_section


def track_plots(plan: PlanView) -> str:
    return "".join(figure(plots.object_tracks(plan, n)) for n in plan.object_names())


def _plan_sections(plan: PlanView, images: Images, attempt: AttemptView | None) -> str:
    r = plan.result
    if r is None:
        return (
            f"<h2 id='{plan.root.name}'>{e(plan.title)}</h2><p class='bad'>No result.json: this planning run did not "
            "finish. Rerun the same command to resume it.</p><h3>VLM calls</h3>" + calls_section(plan.calls, images)
        )
    ok = "<b class='good'>succeeded</b>" if r.get("success") else "<b class='bad'>did not succeed</b>"
    head = (
        f"<p>The planner ({e(r.get('variant'))}, K = {e((r.get('config') or {}).get('k'))}, K_max = {e(plan.k_max)}) "
        f"{ok}: {e(r.get('reason', ''))}. Chosen: #{e(plan.chosen_index)}.</p>"
        + (f"<p class='bad'>Stopped early: {e(r['stopped'])}</p>" if r.get("stopped") else "")
    )
    executed = attempt is not None and attempt.executed
    try:
        tracks = track_plots(plan)
    except MissingDependencyError as exc:
        tracks = f"<p class='bad'>{e(exc)}</p>"
    return (
        f"<h2 id='{plan.root.name}'>{e(plan.title)}</h2>{head}"
        f"<h3>proposals at a glance</h3>{summary_table(plan, executed)}"
        f"<h3>objects over the actions</h3>{tracks}"
        f"<h3>the chosen plan beside its parent</h3>{chosen_vs_parent(plan)}"
        + (f"<h3>after execution</h3>{after_execution(attempt, images)}" if attempt is not None else "")
        + f"<h3>every proposal</h3>{proposals(plan, images)}"
        f"<h3>VLM calls ({len(plan.calls)})</h3>{calls_section(plan.calls, images)}"
    )


def render(run: RunView, images: Images) -> str:
    first = run.plans[0] if run.plans else None
    instruction = first.instruction if first else ""
    obs = first.root / "observation" / "rgb.png" if first else None
    overlay = first.root / "scene" / "overlay.png" if first else None
    try:
        score_plot = figure(plots.scores(run.plans))
    except MissingDependencyError as exc:
        score_plot = f"<p class='bad'>{e(exc)}</p>"
    if run.attempts:
        body = "".join(_plan_sections(a.plan, images, a) for a in run.attempts)
    else:
        body = "".join(_plan_sections(p, images, None) for p in run.plans)
    toc = "".join(f"<a href='#{p.root.name}'>{e(p.title)}</a> " for p in run.plans)
    top = (
        f"<h1>simpact run: {e(run.root.name)}</h1><p><b>instruction:</b> {e(instruction)}</p>"
        + "<div class='shots'>"
        + captioned(images.tag(obs, "the observation", "wide"), "the observation")
        + (
            captioned(images.tag(overlay, "perception overlay", "wide"), "what perception found")
            if overlay and overlay.is_file()
            else ""
        )
        + f"</div><nav>{toc}<a href='#totals'>totals</a></nav>"
        + (f"<h2>demo</h2>{demo_section(run)}" if run.demo else "")
        + (f"<h3>score by iteration</h3>{score_plot}" if score_plot else "")
    )
    totals = f"<h2 id='totals'>totals over the whole run</h2>{totals_section(run)}"
    page = f"{top}{body}{totals}"
    note = f"<p class='muted'>{e(images.describe())}</p>"
    return (
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
        "<meta name='viewport' content='width=device-width, initial-scale=1'>"
        f"<title>simpact run {e(run.root.name)}</title><style>{CSS}</style></head><body>"
        f"{page}{note}<script>{SCRIPT}</script></body></html>"
    )
