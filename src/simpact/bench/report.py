"""The bench's report: the paper's tables from trial records, as Markdown and a self-contained HTML page.

``write_report(bench_dir, records)`` writes ``report/``:

    tables.md     the outcome tables only (success with Wilson intervals, and its main / ablation / K views; VLM
                  use; failure categories; sim versus world; errors): the same records give the same bytes, so two
                  executors' benches compare with ``cmp``
    report.md     those, the computation-time table and the provenance, with the plots as plots/*.png
    report.html   the same page with the plots embedded (base64 PNG), no network assets

Every table names the backend (and model) that produced its trials; the offline stand-in is labelled as what it
is, not a VLM. Tasks are listed alphabetically and methods in the paper's order (simpact and its K variants by K,
the ablations, the CEM baseline, then any other), so the order does not depend on the order trials finished in.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from simpact.bench.stats import mean_sd, wilson_interval
from simpact.bench.trial import FAILURES, OTHER_OUTCOMES, TIME_ROWS

_VARIANT_ORDER = ("simpact", "no_sampler", "no_sim", "no_optimizer", "cem")
OUTCOMES = ("success", *FAILURES, *OTHER_OUTCOMES)
_GROUPS = {  # the paper's tables as views of the success table: the methods each one compares
    "Main table (simpact against the baseline)": lambda v, k: v in ("simpact", "cem") and k is None,
    "Ablation table": lambda v, k: v in ("simpact", "no_sampler", "no_sim", "no_optimizer") and k is None,
    "Sampling length K": lambda v, k: v == "simpact",
}


@dataclass
class Table:
    name: str  # a file-safe key
    title: str
    headers: list[str]
    rows: list[list[str]]
    notes: list[str] = field(default_factory=list)

    def markdown(self) -> str:
        out = [f"### {self.title}", ""]
        out += [f"_{n}_" for n in self.notes] + ([""] if self.notes else [])
        out.append("| " + " | ".join(self.headers) + " |")
        out.append("|" + "|".join("---" for _ in self.headers) + "|")
        out += ["| " + " | ".join(r) + " |" for r in self.rows]
        return "\n".join(out) + "\n"

    def html(self) -> str:
        head = "".join(f"<th>{html.escape(h)}</th>" for h in self.headers)
        body = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in self.rows)
        notes = "".join(f"<p class='note'>{html.escape(n)}</p>" for n in self.notes)
        return f"<h3>{html.escape(self.title)}</h3>{notes}<table><tr>{head}</tr>{body}</table>"


# --- ordering and labels ------------------------------------------------------------------------------------
def _method_key(rec: dict) -> tuple:
    v = rec.get("variant", "")
    rank = _VARIANT_ORDER.index(v) if v in _VARIANT_ORDER else len(_VARIANT_ORDER)
    plain = rec["method"] == v
    return (rank, v, 0 if plain else 1, _k_override(rec) or 0, rec["method"])


def _order(records: Sequence[dict]) -> tuple[list[str], list[str]]:
    tasks = sorted({r["task"] for r in records})
    by_method: dict[str, Any] = {}
    for r in records:
        by_method.setdefault(r["method"], _method_key(r))
    return tasks, sorted(by_method, key=lambda m: by_method[m])


def backend_label(records: Sequence[dict]) -> str:
    """Which backend (and model) answered these trials, saying plainly when it was the offline stand-in."""
    seen: dict[str, set[str]] = {}
    for r in records:
        vlm = r.get("vlm") or {}
        seen.setdefault(str(vlm.get("backend", "?")), set()).update(vlm.get("models") or ())
    parts = []
    for spec in sorted(seen):
        name = spec.split(":", 1)[0]
        models = ", ".join(sorted(seen[spec])) or "no model recorded"
        if name == "offline":
            parts.append("offline (the deterministic offline stand-in, not a VLM)")
        elif name == "replay":
            parts.append(f"replay (recorded answers replayed; models {models})")
        elif name in ("scripted", "fake"):
            parts.append(f"{spec} (a scripted test backend, not a VLM)")
        else:
            parts.append(f"{spec} (model {models})")
    return "Backend: " + ("; ".join(parts) if parts else "none")


def _rate(s: int, n: int) -> str:
    if n == 0:
        return "-"
    lo, hi = wilson_interval(s, n)
    return f"{s}/{n} ({100 * s / n:.0f} %, [{100 * lo:.0f}, {100 * hi:.0f}])"


def _num(v: float, digits: int = 1) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"


# --- tables ---------------------------------------------------------------------------------------------------
def success_table(
    records: Sequence[dict],
    methods: Sequence[str] | None = None,
    name: str = "success",
    title: str = "Success per task and method",
) -> Table:
    tasks, all_methods = _order(records)
    methods = list(methods) if methods is not None else all_methods
    rows = []
    for t in [*tasks, None]:
        row = [t or "all"]
        for m in methods:
            rs = [r for r in records if r["method"] == m and (t is None or r["task"] == t)]
            row.append(_rate(sum(bool(r["success"]) for r in rs), len(rs)))
        rows.append(row)
    sub = [r for r in records if r["method"] in methods]
    return Table(
        name,
        title,
        ["task", *methods],
        rows,
        [
            backend_label(sub),
            "successes/trials (rate, 95 % Wilson interval in %); success is the world's "
            "verdict after the last executed attempt",
        ],
    )


def group_tables(records: Sequence[dict]) -> list[Table]:
    """The paper's main, ablation and K tables: the success table restricted to the methods each compares, where
    the bench ran more than one of them (and not exactly the full table's methods)."""
    _, methods = _order(records)
    first = {r["method"]: r for r in records}
    out = []
    for i, (title, keep) in enumerate(_GROUPS.items()):
        ms = [m for m in methods if keep(first[m]["variant"], _k_override(first[m]))]
        if len(ms) >= 2 and ms != methods and (title != "Sampling length K" or any(_k_override(first[m]) for m in ms)):
            out.append(success_table(records, ms, f"group_{i}", title))
    return out


def _k_override(rec: dict) -> int | None:
    return (rec.get("method_spec") or {}).get("k")


def time_table(records: Sequence[dict]) -> Table:
    _, methods = _order(records)
    ok = [r for r in records if r.get("error") is None]
    rows = []
    for row in (*TIME_ROWS, "overhead", "total"):
        cells = [row]
        for m in methods:
            mu, sd = mean_sd([float(r["seconds"].get(row, 0.0)) for r in ok if r["method"] == m])
            cells.append(f"{_num(mu)} ± {_num(sd)}" if not math.isnan(mu) else "-")
        rows.append(cells)
    resumed = sum(1 for r in ok if r.get("sessions", 1) > 1)
    notes = [
        backend_label(ok),
        "seconds per trial, mean ± sd over the trials that did not raise, all tasks; "
        "construction is perception with Q1-Q5, judging includes judging the real outcome (re-perception "
        "too), overhead is the rest of the trial's wall time (world setup, observing, the planner's own work)",
    ]
    if resumed:
        notes.append(
            f"{resumed} trial(s) were resumed: their times are those of the session that finished them "
            "(answers and rollouts read back from the run directory take almost no time)"
        )
    return Table("time", "Computation time per trial", ["stage", *methods], rows, notes)


def vlm_table(records: Sequence[dict]) -> Table:
    tasks, methods = _order(records)
    rows = []
    any_cost = any((r.get("vlm") or {}).get("cost_usd") is not None for r in records)
    for t in tasks:
        for m in methods:
            rs = [r for r in records if r["task"] == t and r["method"] == m]
            if not rs:
                continue
            v = [r["vlm"] for r in rs]
            costs = [x["cost_usd"] for x in v if x.get("cost_usd") is not None]
            est = any(x.get("tokens_estimated") for x in v)
            rows.append(
                [
                    t,
                    m,
                    str(len(rs)),
                    _num(sum(x["calls"] for x in v) / len(rs)),
                    str(sum(x.get("failed_calls", 0) for x in v)),
                    _num(sum(x["input_tokens"] for x in v) / len(rs), 0) + (" (est.)" if est else ""),
                    _num(sum(x["output_tokens"] for x in v) / len(rs), 0) + (" (est.)" if est else ""),
                    f"{sum(costs) / len(costs):.4f}" if costs else "not recorded",
                ]
            )
    notes = [
        backend_label(records),
        "per trial, means over its trials; failed calls summed; tokens are the "
        "backend's counts (est.: estimated where it reported none)",
    ]
    if not any_cost:
        notes.append("no call recorded a cost")
    return Table(
        "vlm",
        "VLM calls, tokens and cost per trial",
        ["task", "method", "trials", "calls", "failed calls", "input tokens", "output tokens", "cost (USD)"],
        rows,
        notes,
    )


def failure_table(records: Sequence[dict]) -> Table:
    _, methods = _order(records)
    rows = []
    for m in [*methods, None]:
        rs = [r for r in records if m is None or r["method"] == m]
        counts = {o: 0 for o in OUTCOMES}
        for r in rs:
            counts["success" if r["success"] else (r.get("failure") or "error")] += 1
        rows.append([m or "all", str(len(rs)), *(str(counts[o]) for o in OUTCOMES)])
    return Table(
        "failures",
        "Outcomes and failure categories",
        ["method", "trials", *OUTCOMES],
        rows,
        [
            backend_label(records),
            "perception: no scene could be built, or (where the world's ground truth was recorded) the "
            "perceived objects were off and the plan judged successful in simulation failed in the world; "
            "planning: no plan the planner's own simulation judged successful; execution: the world could not "
            "carry the plan out (a waypoint refused, an unreachable pose, a robot error); sim-world "
            "disagreement: judged successful in a simulation of a scene perceived well enough, failed in the "
            "world (without ground truth this includes reconstruction errors the simulation did not reveal); "
            "world fault: the world's own simulation diverged; stopped: a budget ended the run; error: the "
            "trial raised",
        ],
    )


def agreement_table(records: Sequence[dict]) -> Table:
    tasks, _ = _order(records)
    rows = []
    for t in [*tasks, None]:
        pairs = [
            (e["sim"], e["world"])
            for r in records
            if t is None or r["task"] == t
            for e in r.get("sim_vs_world") or ()
            if e["sim"] is not None and e["world"] is not None
        ]
        c = {(a, b): sum(1 for p in pairs if p == (a, b)) for a in (True, False) for b in (True, False)}
        agree = c[(True, True)] + c[(False, False)]
        rows.append(
            [
                t or "all",
                str(len(pairs)),
                str(c[(True, True)]),
                str(c[(True, False)]),
                str(c[(False, True)]),
                str(c[(False, False)]),
                f"{100 * agree / len(pairs):.0f} %" if pairs else "-",
            ]
        )
    return Table(
        "agreement",
        "Simulation versus world, per executed attempt",
        [
            "task",
            "attempts",
            "sim ok / world ok",
            "sim ok / world fail",
            "sim fail / world ok",
            "sim fail / world fail",
            "agreement",
        ],
        rows,
        [
            backend_label(records),
            "sim: the planner's judge on the executed plan's own rollout (attempts "
            "judged without a rollout, as no_sim's, are left out); world: the world's verdict after executing it",
        ],
    )


def error_table(records: Sequence[dict]) -> Table:
    rows = [
        [r["trial"], r["error"]["type"] or "", (r["error"]["message"] or "").replace("\n", " ")[:160]]
        for r in sorted(records, key=lambda r: r["trial"])
        if r.get("error")
    ]
    return Table("errors", "Trials that raised", ["trial", "error", "message"], rows or [["none", "", ""]])


def provenance_table(records: Sequence[dict]) -> Table:
    seen: dict[str, set[str]] = {}

    def add(k: str, v: Any) -> None:
        seen.setdefault(k, set()).add(v if isinstance(v, str) else json.dumps(v, sort_keys=True))

    for r in records:
        p = r.get("provenance") or {}
        add("simpact", str(p.get("simpact")))
        g = p.get("git") or {}
        add("git revision", f"{g.get('revision')}{' (uncommitted changes)' if g.get('dirty') else ''}")
        add("python", str(p.get("python")))
        for lib, ver in (p.get("libraries") or {}).items():
            add(lib, str(ver))
        add("world", r["world"])
        add("backend", str((r.get("vlm") or {}).get("backend")))
        add(f"planner config of {r['method']}", r["config"])
    rows = [[k, "; ".join(sorted(v))] for k, v in seen.items()]
    seeds = sorted({r["seed"] for r in records})
    rows.append(["seeds", ", ".join(map(str, seeds))])
    return Table("provenance", "What produced these results", ["what", "value"], rows)


def outcome_tables(records: Sequence[dict]) -> list[Table]:
    return [
        success_table(records),
        *group_tables(records),
        vlm_table(records),
        failure_table(records),
        agreement_table(records),
        error_table(records),
    ]


# --- plots ----------------------------------------------------------------------------------------------------
def _figure(w: float, h: float):
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as exc:
        from simpact.errors import MissingDependencyError

        raise MissingDependencyError("the bench report's plots need matplotlib: pip install 'simpact[bench]'") from exc
    fig = Figure(figsize=(w, h), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png", metadata={"Software": None})
    return buf.getvalue()


def plots(records: Sequence[dict]) -> dict[str, bytes]:
    """success.png (rate per task and method, Wilson intervals), time.png (mean seconds per stage and method,
    stacked), failures.png (outcomes per method), agreement.png (sim versus world, all tasks)."""
    tasks, methods = _order(records)
    label = backend_label(records)
    out = {}
    fig = _figure(max(6, 1.2 * len(tasks) * max(1, len(methods)) / 2 + 2), 4)
    ax = fig.add_subplot()
    width = 0.8 / max(1, len(methods))
    for j, m in enumerate(methods):
        xs, ys, lo, hi = [], [], [], []
        for i, t in enumerate(tasks):
            rs = [r for r in records if r["task"] == t and r["method"] == m]
            if not rs:
                continue
            s, n = sum(bool(r["success"]) for r in rs), len(rs)
            a, b = wilson_interval(s, n)
            xs.append(i + (j - (len(methods) - 1) / 2) * width)
            ys.append(s / n)
            lo.append(s / n - a)  # wilson_interval is exactly 0 at 0/n and 1 at n/n: never negative
            hi.append(b - s / n)
        ax.bar(xs, ys, width, yerr=[lo, hi], capsize=3, label=m)
    ax.set_xticks(range(len(tasks)), tasks, rotation=20, ha="right")
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success rate (95 % Wilson interval)")
    ax.set_title(label, fontsize=8)
    ax.legend(fontsize=8)
    out["success"] = _png(fig)

    fig = _figure(max(5, 1.1 * len(methods) + 3), 4)
    ax = fig.add_subplot()
    bottom = [0.0] * len(methods)
    for row in (*TIME_ROWS, "overhead"):
        vals = []
        for m in methods:
            mu, _ = mean_sd(
                [float(r["seconds"].get(row, 0.0)) for r in records if r["method"] == m and not r.get("error")]
            )
            vals.append(0.0 if math.isnan(mu) else mu)
        ax.bar(range(len(methods)), vals, 0.6, bottom=bottom, label=row)
        bottom = [b + v for b, v in zip(bottom, vals)]
    ax.set_xticks(range(len(methods)), methods, rotation=20, ha="right")
    ax.set_ylabel("seconds per trial (mean)")
    ax.set_title(label, fontsize=8)
    ax.legend(fontsize=7)
    out["time"] = _png(fig)

    fig = _figure(max(5, 1.1 * len(methods) + 3), 4)
    ax = fig.add_subplot()
    bottom = [0.0] * len(methods)
    for o in OUTCOMES:
        vals = [
            sum(
                1
                for r in records
                if r["method"] == m and ("success" if r["success"] else (r.get("failure") or "error")) == o
            )
            for m in methods
        ]
        if any(vals):
            ax.bar(range(len(methods)), vals, 0.6, bottom=bottom, label=o)
            bottom = [b + v for b, v in zip(bottom, vals)]
    ax.set_xticks(range(len(methods)), methods, rotation=20, ha="right")
    ax.set_ylabel("trials")
    ax.set_title(label, fontsize=8)
    ax.legend(fontsize=7)
    out["failures"] = _png(fig)

    pairs = [
        (e["sim"], e["world"])
        for r in records
        for e in r.get("sim_vs_world") or ()
        if e["sim"] is not None and e["world"] is not None
    ]
    fig = _figure(4, 3.6)
    ax = fig.add_subplot()
    grid = [[sum(1 for p in pairs if p == (s, w)) for w in (True, False)] for s in (True, False)]
    ax.imshow(grid, cmap="Blues", vmin=0)
    for i in range(2):
        for j in range(2):
            ax.text(j, i, str(grid[i][j]), ha="center", va="center")
    ax.set_xticks([0, 1], ["world ok", "world fail"])
    ax.set_yticks([0, 1], ["sim ok", "sim fail"])
    agree = (grid[0][0] + grid[1][1]) / len(pairs) if pairs else float("nan")
    ax.set_title(
        f"sim vs world: {100 * agree:.0f} % agree ({len(pairs)} attempts)" if pairs else "no executed attempt",
        fontsize=9,
    )
    out["agreement"] = _png(fig)
    return out


# --- writing ----------------------------------------------------------------------------------------------------
_CSS = (
    "body{font-family:sans-serif;max-width:1100px;margin:2em auto;color:#222}table{border-collapse:collapse;"
    "margin:.5em 0 1.5em}td,th{border:1px solid #ccc;padding:3px 8px;font-size:13px;text-align:left}"
    "th{background:#f3f3f3}.note{font-size:12px;color:#555;margin:.2em 0}img{max-width:100%}"
)


def sort_records(records: Sequence[dict]) -> list[dict]:
    tasks, methods = _order(records)
    return sorted(records, key=lambda r: (tasks.index(r["task"]), methods.index(r["method"]), r["seed"], r["trial"]))


def write_report(bench_dir: str | Path, records: Sequence[dict], title: str = "simpact bench") -> dict[str, str]:
    """Write ``report/`` (tables.md, report.md, report.html, plots/*.png); returns their paths."""
    records = sort_records(records)
    d = Path(bench_dir) / "report"
    (d / "plots").mkdir(parents=True, exist_ok=True)
    outcome = outcome_tables(records)
    time_t, prov = time_table(records), provenance_table(records)
    head = f"# {title}\n\n{len(records)} trials. {backend_label(records)}.\n\n"
    (d / "tables.md").write_text(head + "\n".join(t.markdown() for t in outcome), encoding="utf-8")
    images = plots(records) if records else {}
    for name, png in images.items():
        (d / "plots" / f"{name}.png").write_bytes(png)
    figs = "".join(f"![{n}](plots/{n}.png)\n\n" for n in images)
    body = [outcome[0], *outcome[1:], time_t, prov]
    (d / "report.md").write_text(head + figs + "\n".join(t.markdown() for t in body), encoding="utf-8")
    imgs = "".join(
        f"<img alt='{n}' src='data:image/png;base64,{base64.b64encode(p).decode()}'>" for n, p in images.items()
    )
    page = (
        f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
        f"<style>{_CSS}</style></head><body><h1>{html.escape(title)}</h1>"
        f"<p>{len(records)} trials. {html.escape(backend_label(records))}.</p>{imgs}"
        + "".join(t.html() for t in body)
        + "</body></html>"
    )
    (d / "report.html").write_text(page, encoding="utf-8")
    return {"tables": str(d / "tables.md"), "markdown": str(d / "report.md"), "html": str(d / "report.html")}
