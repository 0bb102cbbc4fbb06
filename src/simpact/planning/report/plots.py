"""The report's plots, drawn with matplotlib as SVG text: each object's position and tilt over the actions for
every rollout, the judge's score by iteration, and an executed attempt's simulated against its real outcome.

matplotlib comes with ``simpact[bench]``; without it the report says so where the plots would be.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from typing import Any

from simpact.errors import MissingDependencyError
from simpact.planning.report.rundata import AttemptView, ObjectState, PlanView, StepView

MAX_LINES = 40  # rollouts drawn per plot at most (CEM has hundreds): the chosen, the judged, then evenly spaced
_CHOSEN, _OPTIMIZED, _SAMPLED = "#1f5fbf", "#e07b00", "#9a9a9a"


def _figure(w_in: float, h_in: float) -> Any:
    try:
        from matplotlib.backends.backend_svg import FigureCanvasSVG
        from matplotlib.figure import Figure
    except ImportError as exc:
        raise MissingDependencyError("the report's plots need matplotlib: pip install 'simpact[bench]'") from exc
    fig = Figure(figsize=(w_in, h_in), dpi=96)
    FigureCanvasSVG(fig)
    return fig


def _svg(fig: Any) -> str:
    import matplotlib

    buf = io.StringIO()
    with matplotlib.rc_context({"svg.fonttype": "none", "svg.hashsalt": "simpact-report"}):
        fig.savefig(buf, format="svg", bbox_inches="tight", metadata={"Date": None, "Creator": None})
    text = buf.getvalue()
    return text[text.index("<svg") :]  # no XML declaration or DOCTYPE (whose URL a reader might take for an asset)


def _shown(plan: PlanView) -> tuple[list[StepView], int]:
    """The steps whose rollouts are drawn, and how many were left out."""
    with_rollout = [s for s in plan.steps if s.rollout is not None]
    if len(with_rollout) <= MAX_LINES:
        return with_rollout, 0
    keep = {s.index for s in with_rollout if s.index == plan.chosen_index or s.verdict is not None}
    rest = [s for s in with_rollout if s.index not in keep]
    room = max(0, MAX_LINES - len(keep))
    step = max(1, len(rest) // room) if room else len(rest) + 1
    keep |= {s.index for s in rest[::step][:room]}
    shown = [s for s in with_rollout if s.index in keep]
    return shown, len(with_rollout) - len(shown)


def _style(s: StepView, chosen: int | None) -> dict[str, Any]:
    if s.index == chosen:
        return {"color": _CHOSEN, "lw": 2.4, "zorder": 3, "label": f"#{s.index} (chosen)"}
    if s.stage == "optimize":
        return {"color": _OPTIMIZED, "lw": 1.3, "ls": "--", "zorder": 2, "label": "optimized"}
    return {"color": _SAMPLED, "lw": 0.9, "alpha": 0.8, "zorder": 1, "label": "sampled"}


def object_tracks(plan: PlanView, name: str) -> tuple[str, str] | None:
    """(SVG, caption): ``name``'s x, y, z (cm, table frame) and tilt (degrees) at the start and after each
    action, one line per rollout; None when no rollout has the object."""
    steps, left_out = _shown(plan)
    tracks = [(s, [st.get(name) for st in s.rollout.states]) for s in steps if s.rollout is not None]
    tracks = [(s, t) for s, t in tracks if any(o is not None for o in t)]
    if not tracks:
        return None
    rigid = any(o is not None and o.tilt_deg is not None for _, t in tracks for o in t)
    panels = [("x (cm)", 0), ("y (cm)", 1), ("z (cm)", 2)] + ([("tilt (deg)", 3)] if rigid else [])
    fig = _figure(2.6 * len(panels), 2.3)
    axes = fig.subplots(1, len(panels), squeeze=False)[0]
    seen: set[str] = set()
    for s, track in sorted(tracks, key=lambda st: st[0].index == plan.chosen_index):
        style = _style(s, plan.chosen_index)
        label = style.pop("label")
        xs = [i for i, o in enumerate(track) if o is not None]
        for ax, (_, k) in zip(axes, panels, strict=True):
            ys = [_value(track[i], k) for i in xs]
            ax.plot(xs, ys, label=None if label in seen else label, **style)
        seen.add(label)
    for ax, (title, k) in zip(axes, panels, strict=True):
        ax.set_title(f"{name}: {title}" if k == 0 else title, fontsize=9)
        ax.set_xlabel("action (0 = start)", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.ticklabel_format(axis="y", useOffset=False, style="plain")
        lo, hi = ax.get_ylim()
        span = 5.0 if k == 3 else 2.0  # at least 2 cm (5 deg) shown: a still object reads as still
        if hi - lo < span:
            mid = 0.5 * (lo + hi)
            ax.set_ylim(max(mid - span / 2, 0.0) if k == 3 else mid - span / 2, mid + span / 2)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, loc="best")
    caption = f"{name}: position and tilt over the actions, {len(tracks)} rollouts"
    if left_out:
        caption += f" ({left_out} more not drawn)"
    return _svg(fig), caption


def _value(o: ObjectState | None, k: int) -> float:
    if o is None:
        return float("nan")
    if k == 3:
        return float(o.tilt_deg) if o.tilt_deg is not None else float("nan")
    return 100.0 * o.position_m[k]


def scores(plans: Sequence[PlanView]) -> tuple[str, str] | None:
    """(SVG, caption): each judged proposal's score by iteration (0: the samples), success filled; one panel per
    planning run; None when nothing was judged."""
    judged = [(p, [s for s in p.steps if s.verdict is not None]) for p in plans]
    judged = [(p, js) for p, js in judged if js]
    if not judged:
        return None
    fig = _figure(3.2 * len(judged), 2.4)
    axes = fig.subplots(1, len(judged), squeeze=False)[0]
    for ax, (p, js) in zip(axes, judged, strict=True):
        for s in js:
            v = s.verdict or {}
            ok = bool(v.get("success"))
            ax.scatter(
                [s.iteration],
                [float(v.get("score") or 0.0)],
                s=60 if s.index == p.chosen_index else 30,
                color="#2a9d2a" if ok else "#c33",
                marker="o" if ok else "x",
                zorder=3,
            )
        its = sorted({s.iteration for s in js})
        best = [max(float((s.verdict or {}).get("score") or 0.0) for s in js if s.iteration == i) for i in its]
        ax.plot(its, best, color="#555", lw=1, zorder=2)
        ax.set_ylim(-0.05, 1.05)
        ax.set_xticks(range(0, max(its) + 1))
        ax.set_xlabel("iteration (0 = samples)", fontsize=8)
        ax.set_ylabel("judge's score", fontsize=8)
        ax.set_title(p.title, fontsize=9)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    return _svg(fig), "the judge's score of each judged proposal by iteration (o success, x failure; line: best)"


def sim_vs_real(attempt: AttemptView, names: Sequence[str]) -> tuple[str, str] | None:
    """(SVG, caption): seen from above, each object's start, simulated end (the executed plan's rollout) and real
    end (perceived after execution), and its tilt simulated and real; None without both outcomes."""
    plan = attempt.plan
    chosen = next((s for s in plan.steps if s.index == plan.chosen_index), None)
    if chosen is None or chosen.rollout is None or attempt.after is None:
        return None
    sim = chosen.rollout.states[-1]
    names = [n for n in names if n in sim or n in attempt.after]
    if not names:
        return None
    fig = _figure(7.0, 3.0)
    top, tilt = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.4, 1]})
    for i, n in enumerate(names):
        c = f"C{i % 10}"
        start, s_end, r_end = plan.start.get(n), sim.get(n), attempt.after.get(n)
        for o, marker, what in ((start, "o", "start"), (s_end, "^", "simulated"), (r_end, "s", "real")):
            if o is not None:
                top.scatter(
                    [100 * o.position_m[0]],
                    [100 * o.position_m[1]],
                    color=c,
                    marker=marker,
                    s=40,
                    label=f"{n} {what}",
                    facecolors="none" if what == "start" else c,
                )
                if start is not None and o is not start:
                    top.plot(
                        [100 * start.position_m[0], 100 * o.position_m[0]],
                        [100 * start.position_m[1], 100 * o.position_m[1]],
                        color=c,
                        lw=0.8,
                        ls="-" if what == "simulated" else ":",
                    )
    top.set_xlabel("x (cm)", fontsize=8)
    top.set_ylabel("y (cm)", fontsize=8)
    top.set_aspect("equal", adjustable="datalim")
    top.set_title("seen from above (table frame)", fontsize=9)
    top.legend(fontsize=6, loc="best")
    top.tick_params(labelsize=7)
    top.grid(alpha=0.3)
    rigid = [n for n in names if (sim.get(n) or attempt.after.get(n) or ObjectState((0, 0, 0))).tilt_deg is not None]
    xs = range(len(rigid))
    tilt.bar([x - 0.2 for x in xs], [_tilt(sim.get(n)) for n in rigid], width=0.4, label="simulated", color="#1f5fbf")
    tilt.bar(
        [x + 0.2 for x in xs], [_tilt(attempt.after.get(n)) for n in rigid], width=0.4, label="real", color="#e07b00"
    )
    tilt.set_xticks(list(xs))
    tilt.set_xticklabels(rigid, fontsize=7, rotation=20)
    tilt.set_ylim(0.0, max(5.0, tilt.get_ylim()[1]))
    tilt.set_ylabel("tilt (deg)", fontsize=8)
    tilt.set_title("tilt at the end", fontsize=9)
    tilt.legend(fontsize=7)
    tilt.tick_params(labelsize=7)
    return _svg(fig), f"attempt {attempt.number}: the simulated outcome of the executed plan beside the real one"


def _tilt(o: ObjectState | None) -> float:
    return float(o.tilt_deg) if o is not None and o.tilt_deg is not None else 0.0
