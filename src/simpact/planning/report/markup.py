"""Small pieces of the report's HTML: escaping, tables, values with their units, and verdicts as sentences."""

from __future__ import annotations

import html
import textwrap
from collections.abc import Mapping, Sequence
from typing import Any

from simpact.planning.report.images import svg_data_url


def e(v: Any) -> str:
    return html.escape(str(v))


def table(headers: Sequence[str], rows: Sequence[Sequence[str]], cls: str = "") -> str:
    """A table of already escaped cells."""
    c = f' class="{cls}"' if cls else ""
    head = "".join(f"<th>{h}</th>" for h in headers)
    body = "".join("<tr>" + "".join(f"<td>{cell}</td>" for cell in r) + "</tr>" for r in rows)
    return f"<table{c}><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def shorten(text: str, width: int = 160) -> str:
    """``text`` on one line, cut at a word boundary with an ellipsis when longer than ``width``."""
    return textwrap.shorten(" ".join(str(text).split()), width=width, placeholder=" …")


def value(name: str, v: Any) -> str:
    """A measured value with its unit, read from the name's suffix (``_m`` metres shown in cm, ``_deg``, ...)."""
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, float)):
        x = float(v)
        for suffix, unit, scale in (
            ("_m_s", "cm/s", 100.0),
            ("_rad_s", "rad/s", 1.0),
            ("_m", "cm", 100.0),
            ("_deg", "deg", 1.0),
            ("_rad", "rad", 1.0),
            ("_s", "s", 1.0),
            ("_kg", "kg", 1.0),
        ):
            if name.endswith(suffix):
                return f"{x * scale:.2f} {unit}"
        return f"{x:.4g}"
    if isinstance(v, (list, tuple)) and all(isinstance(x, (int, float)) for x in v):
        scale, unit = (100.0, " cm") if name.endswith("_m") else (1.0, "")
        return "(" + ", ".join(f"{float(x) * scale:.2f}" for x in v) + ")" + unit
    return str(v)


def label(name: str) -> str:
    """``pink_bottom_above_blue_bottom_m`` -> ``pink bottom above blue bottom``."""
    for suffix in ("_m_s", "_rad_s", "_m", "_deg", "_rad", "_s", "_kg"):
        if name.endswith(suffix):
            name = name[: -len(suffix)]
            break
    return name.replace("_", " ")


def kv_table(d: Mapping[str, Any]) -> str:
    """A mapping as a two-column table of names and values with units; nested mappings as nested tables."""
    rows = []
    for k, v in d.items():
        if isinstance(v, Mapping):
            cell = kv_table(v) if v else "<i>none</i>"
        elif isinstance(v, (list, tuple)) and v and all(isinstance(x, Mapping) for x in v):
            cell = "".join(kv_table(x) for x in v)
        elif v is None:
            cell = "<i>none</i>"
        else:
            cell = e(value(str(k), v))
        rows.append([e(label(str(k))), cell])
    return table(["", ""], rows, "kv")


_SOURCES = {
    "judge": "The judge",
    "verify": "The verifier (no simulation)",
    "select": "The selector",
    "rollout": "The simulation",
}


def verdict_sentence(v: Mapping[str, Any] | None, stage: str = "", variant: str = "") -> str:
    """A verdict on a proposal as one sentence (HTML)."""
    if not v:
        if stage == "sample" and variant == "simpact":
            return (
                "<p class='muted'>Not judged: Algorithm 1 judges only the optimized proposals; "
                "the optimizer saw this rollout.</p>"
            )
        return "<p class='muted'>Not judged.</p>"
    ok = bool(v.get("success"))
    who = _SOURCES.get(str(v.get("source", "judge")), str(v.get("source")))
    says = "predicts" if v.get("source") == "verify" else "says"
    score = v.get("score")
    sc = f", score {float(score):.2f}" if isinstance(score, (int, float)) else ""
    reason = str(v.get("reasoning") or v.get("reason") or "").strip()
    mark = "<b class='good'>success</b>" if ok else "<b class='bad'>failure</b>"
    return f"<p>{e(who)} {says} {mark}{sc}{': ' + e(reason) if reason else '.'}</p>"


def world_sentence(w: Any) -> str:
    """The world's own verdict on an executed attempt (its ground truth) as one sentence (HTML)."""
    if w is None:
        return "<p class='muted'>The world gives no verdict of its own (no ground truth).</p>"
    if not isinstance(w, Mapping):
        return f"<p>The world says: {e(w)}</p>"
    mark = "<b class='good'>success</b>" if w.get("success") else "<b class='bad'>failure</b>"
    reason = str(w.get("reason") or "").strip()
    return f"<p>The world (ground truth) says {mark}{': ' + e(reason) if reason else '.'}</p>"


def captioned(img: str, caption: str) -> str:
    """An image tag with its caption."""
    return f"<figure>{img}<figcaption>{e(caption)}</figcaption></figure>"


def figure(svg_caption: tuple[str, str] | None) -> str:
    """A plot (SVG text and its caption) as an inline image with its caption; "" for no plot."""
    if svg_caption is None:
        return ""
    svg, caption = svg_caption
    return (
        f"<figure class='plot'><img class='plot' src='{svg_data_url(svg)}' alt='plot: {e(caption)}'>"
        f"<figcaption>{e(caption)}</figcaption></figure>"
    )
