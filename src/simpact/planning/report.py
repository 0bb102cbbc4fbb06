"""``simpact report RUN_DIR``: one self-contained HTML page of a planning (or demo) run directory.

It shows the instruction and the initial image, every proposal with its description and actions, each rollout's
screenshots per snapshot with an animation of them, the VLM's reasoning, the judge's verdicts, timings, and VLM calls,
tokens and cost per stage. Images are inlined as base64 data URLs; the page loads nothing from the network.
"""

from __future__ import annotations

import base64
import html
import json
import os
from pathlib import Path
from typing import Any

from simpact.core.io import read_json
from simpact.errors import ConfigError

_CSS = """
body{font-family:system-ui,sans-serif;margin:1.5em;max-width:1400px;color:#222}
h1{font-size:1.4em} h2{font-size:1.2em;border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.6em}
h3{font-size:1.05em;margin:.3em 0}
.step{border:1px solid #ddd;border-radius:6px;padding:.6em .8em;margin:.8em 0}
.ok{border-left:6px solid #2a2} .bad{border-left:6px solid #c33} .none{border-left:6px solid #999}
.chosen{box-shadow:0 0 0 3px #36c}
.shots{display:flex;flex-wrap:wrap;gap:4px;align-items:flex-start}
.shots figure{margin:0;font-size:.75em;text-align:center}
.shots img{width:200px;border:1px solid #ccc}
.anim{position:relative;width:260px;height:195px} .anim img{position:absolute;left:0;top:0;width:260px;opacity:0;
 animation-iteration-count:infinite;animation-timing-function:steps(1,end)}
table{border-collapse:collapse;font-size:.9em} td,th{border:1px solid #ccc;padding:2px 8px;text-align:left}
code,pre{font-size:.8em;background:#f6f6f6} pre{white-space:pre-wrap;max-height:400px;overflow:auto;padding:.5em}
.tag{display:inline-block;padding:0 .5em;border-radius:3px;background:#eee;margin-right:.4em;font-size:.85em}
"""


_LINK_BASE: list[Path | None] = [None]  # set by render_report: link images relative to it instead of inlining


def _img(path: Path, width: int | None = None, alt: str = "") -> str:
    if not path.is_file():
        return ""
    w = f' style="width:{width}px"' if width else ""
    base = _LINK_BASE[0]
    if base is not None:
        src = html.escape(Path(os.path.relpath(path.resolve(), base.resolve())).as_posix())
    else:
        mime = "image/gif" if path.suffix == ".gif" else "image/png"
        src = f"data:{mime};base64,{base64.b64encode(path.read_bytes()).decode('ascii')}"
    return f'<img src="{src}" alt="{html.escape(alt)}"{w}>'


def _e(v: Any) -> str:
    return html.escape(str(v))


def _actions(proposal: dict | None) -> str:
    if not proposal:
        return "<p><i>no proposal</i></p>"
    rows = []
    for a in proposal.get("action_sequence", []):
        params = ", ".join(
            f"{k}={v:+.3f}" if isinstance(v, (int, float)) else f"{k}={v}"
            for k, v in a.items()
            if k not in ("type", "reasoning")
        )
        rows.append(
            f"<tr><td><code>{_e(a.get('type'))}</code></td><td>{_e(params)}</td>"
            f"<td>{_e(a.get('reasoning', ''))}</td></tr>"
        )
    return (
        f"<p>{_e(proposal.get('description', ''))}</p><table><tr><th>action</th><th>parameters</th>"
        f"<th>reasoning</th></tr>{''.join(rows)}</table>"
    )


def _animation(frames: list[Path]) -> str:
    if len(frames) < 2:
        return ""
    n = len(frames)
    period = 0.8 * n
    imgs = "".join(
        _img(f).replace(
            "<img ",
            f'<img style="animation-name:flip{n};animation-duration:{period:.1f}s;animation-delay:{0.8 * i:.1f}s" ',
            1,
        )
        for i, f in enumerate(frames)
    )
    keys = f"<style>@keyframes flip{n}{{0%{{opacity:1}}{100 / n:.2f}%{{opacity:0}}100%{{opacity:0}}}}</style>"
    return f'{keys}<figure><div class="anim">{imgs}</div><figcaption>animation</figcaption></figure>'


def _rollout(root: Path, rel: str | None) -> str:
    if not rel:
        return ""
    d = root / rel
    ctx = read_json(d / "rollout.json") or {}
    shots = sorted(d.glob("rollout_screenshot_[0-9]*.png"), key=lambda p: int(p.stem.rsplit("_", 1)[1]))
    frames = (
        [d / "rollout_screenshot_initial.png"] + shots if (d / "rollout_screenshot_initial.png").is_file() else shots
    )
    figs = "".join(
        f"<figure>{_img(p, alt=p.name)}<figcaption>"
        f"{'initial' if 'initial' in p.name else 'after action ' + p.stem.rsplit('_', 1)[1]}</figcaption></figure>"
        for p in frames
    )
    gif = d / str(ctx.get("animation", "")) if ctx.get("animation") else None
    anim = f"<figure>{_img(gif, 260)}<figcaption>animation</figcaption></figure>" if gif else _animation(frames)
    status = "ran to the end" if ctx.get("ok", True) else f"FAILED: {ctx.get('failure')}"
    final = (ctx.get("snapshots") or [{}])[-1].get("objects", {})
    pos = "; ".join(f"{_e(n)} at {_e(o.get('position'))}" for n, o in final.items())
    return (
        f"<p class='tag'>rollout {_e(rel)}: {_e(status)}</p><p><small>final: {pos}</small></p>"
        f"<div class='shots'>{figs}{anim}</div>"
    )


def _verdict(v: dict | None) -> str:
    if not v:
        return "<p><i>not judged</i></p>"
    mark = "success" if v.get("success") else "failure"
    return (
        f"<p><b>{_e(v.get('source', 'judge'))}: {mark}</b> (score {_e(v.get('score'))}) - "
        f"{_e(v.get('reasoning', ''))}</p>"
    )


def _calls(root: Path) -> str:
    rows = []
    for d in sorted((root / "calls").glob("[0-9]*_*")) if (root / "calls").is_dir() else []:
        req, rep, err = read_json(d / "request.json") or {}, read_json(d / "reply.json"), read_json(d / "error.json")
        parsed = (rep or {}).get("parsed") or {}
        reasoning = parsed.get("reasoning") or "; ".join(
            str(p.get("description", "")) for p in parsed.get("action_proposals", []) if isinstance(p, dict)
        )
        cost = (rep or {}).get("cost_usd")
        status = (
            (
                f"{rep.get('input_tokens', 0)} in / {rep.get('output_tokens', 0)} out tokens"
                f"{' (estimated)' if rep.get('tokens_estimated') else ''}, "
                f"{'' if cost is None else f'${cost:.4f}, '}{rep.get('latency_s', 0)} s"
            )
            if rep
            else (f"ERROR {err.get('error')}: {err.get('message')}" if err else "unfinished")
        )
        rows.append(
            f"<details><summary><code>{_e(d.name)}</code> {_e(req.get('role'))} - {_e(status)} - "
            f"{_e(str(reasoning)[:200])}</summary><h3>system</h3><pre>{_e(req.get('system', ''))}</pre>"
            f"<h3>user text (images: {_e(', '.join(req.get('images', [])))})</h3><pre>{_e(req.get('text', ''))}</pre>"
            f"<h3>reply</h3><pre>{_e((rep or {}).get('text', ''))}</pre></details>"
        )
    return "".join(rows) or "<p><i>no VLM calls</i></p>"


def _timings(result: dict) -> str:
    secs = result.get("seconds", {})
    tok = result.get("tokens", {})
    rows = "".join(f"<tr><td>{_e(k)}</td><td>{float(v):.3f}</td></tr>" for k, v in secs.items())
    by_role = "".join(
        f"<tr><td>{_e(r)}</td><td>{_e(t.get('input'))}</td><td>{_e(t.get('output'))}</td></tr>"
        for r, t in (tok.get("by_role") or {}).items()
    )
    return (
        f"<table><tr><th>stage</th><th>seconds</th></tr>{rows}</table><p>VLM calls: {_e(result.get('vlm_calls'))}, "
        f"rollouts: {_e(result.get('rollouts'))}, resumed calls: {_e(result.get('resumed_calls'))}</p>"
        f"{_vlm_use(result.get('vlm') or {})}"
        f"<table><tr><th>role</th><th>input tokens</th><th>output tokens</th></tr>{by_role}</table>"
    )


def _vlm_use(vlm: dict) -> str:
    """Calls, tokens and cost per stage (``CallStats.to_json``), with the totals."""
    if not vlm:
        return ""
    rows = "".join(
        f"<tr><td>{_e(st)}</td><td>{_e(d.get('calls'))}</td><td>{_e(d.get('input_tokens'))}</td>"
        f"<td>{_e(d.get('output_tokens'))}</td><td>${float(d.get('cost_usd', 0.0)):.4f}</td></tr>"
        for st, d in (vlm.get("by_stage") or {}).items()
    )
    notes = []
    if vlm.get("tokens_estimated_calls"):
        notes.append(f"{vlm['tokens_estimated_calls']} call(s) with estimated tokens")
    if vlm.get("unpriced_calls"):
        notes.append(f"{vlm['unpriced_calls']} call(s) of an unpriced model (cost unknown)")
    if vlm.get("deduplicated"):
        notes.append(f"{vlm['deduplicated']} repeated request(s) answered without a call")
    total = (
        f"<tr><th>total</th><th>{_e(vlm.get('calls'))}</th><th>{_e(vlm.get('input_tokens'))}</th>"
        f"<th>{_e(vlm.get('output_tokens'))}</th><th>${float(vlm.get('cost_usd', 0.0)):.4f}</th></tr>"
    )
    return (
        f"<table><tr><th>stage</th><th>VLM calls</th><th>input tokens</th><th>output tokens</th><th>cost (USD)</th>"
        f"</tr>{rows}{total}</table>" + (f"<p><small>{_e('; '.join(notes))}</small></p>" if notes else "")
    )


def _plan_section(root: Path, title: str) -> str:
    result = read_json(root / "result.json")
    if result is None:
        return f"<h2>{_e(title)}</h2><p><i>no result.json (the run did not finish; resume it)</i></p>{_calls(root)}"
    chosen = result.get("chosen_index")
    steps = []
    for s in result.get("history", []):
        v = s.get("verdict")
        cls = "none" if not v else ("ok" if v.get("success") else "bad")
        if s.get("error"):
            cls = "bad"
        mark = " chosen" if s.get("index") == chosen else ""
        err = f"<p><b>error:</b> <code>{_e(s['error'])}</code></p>" if s.get("error") else ""
        steps.append(
            f"<div class='step {cls}{mark}'><h3>#{_e(s.get('index'))} <span class='tag'>{_e(s.get('stage'))}"
            f"</span>{'<span class=tag>chosen</span>' if mark else ''}</h3>{_actions(s.get('proposal'))}{err}"
            f"{_verdict(v)}{_rollout(root, s.get('rollout_dir'))}</div>"
        )
    head = (
        f"<p><b>variant</b> {_e(result.get('variant'))} &nbsp; <b>success</b> {_e(result.get('success'))} &nbsp; "
        f"<b>chosen</b> #{_e(chosen)} ({_e(result.get('reason'))})</p>"
        + (f"<p><b>stopped:</b> {_e(result['stopped'])}</p>" if result.get("stopped") else "")
    )
    return (
        f"<h2>{_e(title)}</h2>{head}<h3>timings and tokens</h3>{_timings(result)}<h3>proposals and rollouts</h3>"
        f"{''.join(steps)}<h3>VLM calls</h3>{_calls(root)}"
    )


def render_report(run_dir: str | Path, link_base: str | Path | None = None) -> str:
    """The HTML page of ``run_dir`` (a planning run, or a demo run with attempt_N subdirectories). Images are
    inlined as base64, or, with ``link_base`` (the folder the page will be written to, inside the run
    directory), linked relative to it."""
    _LINK_BASE[0] = Path(link_base) if link_base is not None else None
    try:
        return _render(Path(run_dir))
    finally:
        _LINK_BASE[0] = None


def _render(root: Path) -> str:
    if not root.is_dir():
        raise ConfigError(f"{root} is not a run directory (make one with `simpact plan` or `simpact demo`)")
    attempts = sorted((p for p in root.glob("attempt_*") if p.is_dir()), key=lambda p: int(p.name.split("_")[1]))
    first = attempts[0] if attempts else root
    instruction = ""
    if (first / "observation" / "instruction.txt").is_file():
        instruction = (first / "observation" / "instruction.txt").read_text().strip()
    summary = read_json(root / "demo.json")
    top = ""
    if summary:
        top = "<h2>demo</h2><pre>" + _e(json.dumps(summary, indent=1)) + "</pre>"
    sections = (
        "".join(
            _plan_section(a, f"attempt {a.name.split('_')[1]}")
            + (
                f"<h3>after execution</h3>{_img(a / 'after' / 'rgb.png', 420)}"
                f"<pre>{_e(json.dumps(read_json(a / 'attempt.json'), indent=1))}</pre>"
                if (a / "after").is_dir()
                else ""
            )
            for a in attempts
        )
        if attempts
        else _plan_section(root, "plan")
    )
    css = _CSS
    return (
        f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>simpact run {_e(root.name)}</title>"
        f"<style>{css}</style></head><body><h1>simpact run: {_e(root.name)}</h1>"
        f"<p><b>instruction:</b> {_e(instruction)}</p>{_img(first / 'observation' / 'rgb.png', 480, 'initial')}"
        f"{top}{sections}</body></html>"
    )


def write_report(run_dir: str | Path, out: str | Path | None = None, inline: bool | None = None) -> Path:
    """Write the page (default ``RUN_DIR/report.html``). ``inline=None``: base64 images when the page lies outside
    the run directory, relative links (a much smaller page) when inside it."""
    path = Path(out) if out is not None else Path(run_dir) / "report.html"
    path.parent.mkdir(parents=True, exist_ok=True)
    inside = path.resolve().is_relative_to(Path(run_dir).resolve())
    use_inline = (not inside) if inline is None else inline
    path.write_text(render_report(run_dir, None if use_inline else path.parent), encoding="utf-8")
    return path
