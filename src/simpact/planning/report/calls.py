"""The VLM's own view of a run: every journaled call, collapsible, with the images it sent, its system prompt and
text in full, and its reply pretty-printed."""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

from simpact.planning.report.images import Images
from simpact.planning.report.markup import e, shorten
from simpact.planning.report.rundata import CallView


def compact_json(v: Any, indent: int = 0, width: int = 100) -> str:
    """``v`` as indented JSON, with any list or object that fits in ``width`` characters kept on one line."""
    flat = json.dumps(v, ensure_ascii=False)
    if len(flat) + indent <= width or not isinstance(v, (dict, list)) or not v:
        return flat
    pad = " " * (indent + 2)
    if isinstance(v, dict):
        items = [
            f"{pad}{json.dumps(k, ensure_ascii=False)}: {compact_json(x, indent + 2, width)}" for k, x in v.items()
        ]
        return "{\n" + ",\n".join(items) + "\n" + " " * indent + "}"
    items = [pad + compact_json(x, indent + 2, width) for x in v]
    return "[\n" + ",\n".join(items) + "\n" + " " * indent + "]"


def _pretty(reply: dict[str, Any]) -> tuple[str, str | None]:
    """The reply as indented JSON when it is JSON (what was parsed from it), and the raw text when that differs."""
    text = str(reply.get("text", ""))
    parsed = reply.get("parsed")
    if parsed is None:
        try:
            parsed = json.loads(text)
        except ValueError:
            return text, None
    pretty = compact_json(parsed)
    try:
        same = json.loads(text) == parsed
    except ValueError:
        same = False
    return pretty, None if same else text


def gist(call: CallView) -> str:
    """What the reply says in a line: its reasoning, or its proposals' descriptions."""
    parsed = (call.reply or {}).get("parsed") or {}
    if not isinstance(parsed, dict):
        return ""
    if parsed.get("reasoning"):
        return str(parsed["reasoning"])
    props = [p.get("description", "") for p in parsed.get("action_proposals") or [] if isinstance(p, dict)]
    if props:
        return "; ".join(str(p) for p in props)
    return ", ".join(f"{k}: {v}" for k, v in parsed.items() if isinstance(v, (str, int, float, bool)))


def _status(call: CallView) -> str:
    rep, err = call.reply, call.error
    if rep:
        cost = rep.get("cost_usd")
        tokens = f"{rep.get('input_tokens', 0)} in / {rep.get('output_tokens', 0)} out tokens"
        if rep.get("tokens_estimated"):
            tokens += " (estimated)"
        price = "unpriced" if cost is None else f"${float(cost):.4f}"
        return f"{tokens}, {price}, {float(rep.get('latency_s') or 0.0):.2f} s"
    if err:
        return f"failed: {err.get('error')}: {err.get('message')}"
    return "unfinished (no reply yet: resume the run)"


def call_block(call: CallView, images: Images) -> str:
    req = call.request
    figs = "".join(
        f"<figure>{images.tag(p, f'{call.name}/{p.name}', 'thumb')}<figcaption>{e(p.name)}</figcaption></figure>"
        for p in call.images
        if p.is_file()
    )
    missing = [p.name for p in call.images if not p.is_file()]
    reply = ""
    if call.reply:
        pretty, raw = _pretty(dict(call.reply))
        reply = f"<h4>reply ({e(call.reply.get('model', ''))})</h4><pre class='reply'>{e(pretty)}</pre>"
        if raw is not None:
            reply += f"<details><summary>the reply's raw text</summary><pre>{e(raw)}</pre></details>"
    elif call.error:
        reply = f"<h4>error</h4><p>{e(call.error.get('error'))}: {e(call.error.get('message'))}</p>"
    summary = gist(call)
    return (
        f"<details class='call'><summary><code>{e(call.name)}</code> <span class='tag'>{e(call.role)}</span> "
        f"{e(_status(call))}{' — ' + e(shorten(summary, 180)) if summary else ''}</summary>"
        f"<p class='muted'>backend {e(req.get('backend', '?'))}, model {e(req.get('model', '?'))}, schema "
        f"{e(req.get('schema') or 'none')}</p>"
        + (f"<h4>images sent ({len(call.images)})</h4><div class='shots'>{figs}</div>" if call.images else "")
        + (f"<p class='bad'>missing image files: {e(', '.join(missing))}</p>" if missing else "")
        + f"<h4>system prompt</h4><pre>{e(req.get('system', ''))}</pre>"
        f"<h4>user text</h4><pre>{e(req.get('text', ''))}</pre>{reply}</details>"
    )


def calls_section(calls: Sequence[CallView], images: Images) -> str:
    if not calls:
        return "<p class='muted'>No VLM calls were journaled.</p>"
    return "".join(call_block(c, images) for c in calls)
