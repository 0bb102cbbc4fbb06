"""The prompts (package data in ``simpact/vlm/prompts/*.md``) and the functions that fill them.

Each role has a system prompt ``ROLE.md`` (the paper's l_sample, l_opt, ...) and a user template
``ROLE_user.md``; ``physics.md`` holds the system prompt and the questions Q1-Q5 under ``## Qn`` headings.
Templates use ``string.Template`` ``$fields``; every field must be given (a missing one is a ConfigError).
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping, Sequence
from functools import cache
from importlib import resources
from string import Template
from typing import Any

from simpact.errors import ConfigError

PROMPT_NAMES = ("sample", "optimize", "judge", "select", "verify")
PHYSICS_QUESTIONS = ("q1", "q2", "q3", "q4", "q5")


@cache
def load(name: str) -> str:
    """The raw text of ``prompts/NAME.md``."""
    try:
        return (resources.files("simpact.vlm") / "prompts" / f"{name}.md").read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"no prompt {name!r}; valid: {', '.join(available())}") from None


def available() -> list[str]:
    return sorted(p.name[:-3] for p in (resources.files("simpact.vlm") / "prompts").iterdir() if p.name.endswith(".md"))


def fill(template: str, **fields: Any) -> str:
    """``template`` with every ``$field`` substituted (non-strings as JSON); a missing field is an error."""
    values = {k: v if isinstance(v, str) else to_json(v) for k, v in fields.items()}
    try:
        return Template(template).substitute(values)
    except KeyError as exc:
        raise ConfigError(f"prompt field {exc.args[0]!r} was not given (given: {sorted(fields)})") from None


def render(name: str, **fields: Any) -> str:
    return fill(load(name), **fields)


def to_json(value: Any) -> str:
    """Compact-but-readable JSON for prompts: floats keep 4 decimals, numpy arrays become lists."""

    def conv(v: Any) -> Any:
        if hasattr(v, "tolist"):
            v = v.tolist()
        if isinstance(v, float):
            return round(v, 4)
        if isinstance(v, Mapping):
            return {str(k): conv(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [conv(x) for x in v]
        if hasattr(v, "model_dump"):
            return conv(v.model_dump())
        return v

    return json.dumps(conv(value), indent=2)


def _names(image_names: Sequence[str]) -> str:
    return ", ".join(image_names) if image_names else "(no image)"


# ---- per-role builders: (system, user text) -------------------------------------------------------------
def sample_prompt(
    instruction: str, scene_context: Mapping[str, Any], n_proposals: int, image_names: Sequence[str] = ("fig_0.png",)
) -> tuple[str, str]:
    """The sampling call (l_sample): '#' becomes ``n_proposals``."""
    if n_proposals < 1:
        raise ConfigError(f"n_proposals must be >= 1, got {n_proposals}")
    system = render("sample", n_proposals=str(n_proposals))
    user = render(
        "sample_user",
        instruction=instruction,
        scene_context=scene_context,
        n_proposals=str(n_proposals),
        image_names=_names(image_names),
    )
    return system, user


def optimize_prompt(
    instruction: str, scene_context: Mapping[str, Any], rollouts: Sequence[Mapping[str, Any]]
) -> tuple[str, str]:
    """The optimization call (l_opt). Each rollout is a JSON-able mapping (its action sequence, rollout context
    with screenshot names fig_i.png, and verdict); they are listed as ``Rollout i`` blocks."""
    blocks = "\n\n".join(f"Rollout {i}:\n```json\n{to_json(r)}\n```" for i, r in enumerate(rollouts))
    user = render(
        "optimize_user",
        instruction=instruction,
        scene_context=scene_context,
        n_rollouts=str(len(rollouts)),
        rollouts=blocks or "(none)",
    )
    return load("optimize"), user


def judge_outcome(
    initial: Mapping[str, Any],
    final: Mapping[str, Any],
    contacts: Mapping[str, bool] | None = None,
    *,
    source: str = "simulation",
    rollout_index: int | None = None,
) -> dict[str, Any]:
    """The judge's evidence about one rollout (``source="simulation"``, with its index) or one real execution
    (``source="real"``, the perceived states before and after): initial and final snapshot, contacts."""
    out: dict[str, Any] = {"source": source}
    if rollout_index is not None:
        out["rollout_index"] = int(rollout_index)
    return {**out, "initial": dict(initial), "final": dict(final), "contacts": dict(contacts or {})}


def judge_prompt(
    instruction: str,
    scene_context: Mapping[str, Any],
    outcome: Mapping[str, Any],
    image_names: Sequence[str] = ("fig_0.png",),
) -> tuple[str, str]:
    """The judge call: the scene before the actions (the planning prompt's scene context) and the ``outcome``
    (:func:`judge_outcome`). A backend's request context should carry exactly these two, nothing more."""
    return load("judge"), render(
        "judge_user",
        instruction=instruction,
        scene_context=scene_context,
        outcome=outcome,
        image_names=_names(image_names),
    )


def select_prompt(
    instruction: str, scene_context: Mapping[str, Any], rollouts: Sequence[Mapping[str, Any]]
) -> tuple[str, str]:
    """Pick the best of a group; each rollout mapping should name its screenshot (fig_i.png) and final state."""
    if not rollouts:
        raise ConfigError("select_prompt needs at least one rollout")
    n = len(rollouts)
    blocks = "\n\n".join(f"Rollout {i}:\n```json\n{to_json(r)}\n```" for i, r in enumerate(rollouts))
    system = render("select", group_size=str(n), last_index=str(n - 1))
    return system, render(
        "select_user", instruction=instruction, scene_context=scene_context, group_size=str(n), rollouts=blocks
    )


def verify_prompt(
    instruction: str,
    scene_context: Mapping[str, Any],
    proposal: Mapping[str, Any] | Any,
    image_names: Sequence[str] = ("fig_0.png",),
) -> tuple[str, str]:
    return load("verify"), render(
        "verify_user",
        instruction=instruction,
        scene_context=scene_context,
        proposal=proposal,
        image_names=_names(image_names),
    )


@cache
def _physics_sections() -> tuple[str, dict[str, str]]:
    text = load("physics")
    parts = re.split(r"^## (Q[1-5])\s*$", text, flags=re.M)
    system, rest = parts[0].strip(), parts[1:]
    return system, {rest[i].lower(): rest[i + 1].strip() for i in range(0, len(rest), 2)}


def physics_prompt(question: str, *, instruction: str = "", object: str = "") -> tuple[str, str]:  # noqa: A002
    """Question Q1 (needs ``instruction``) or Q2-Q5 (need ``object``): (system, user text)."""
    system, sections = _physics_sections()
    q = question.lower()
    if q not in sections:
        raise ConfigError(f"unknown physics question {question!r}; valid: {', '.join(PHYSICS_QUESTIONS)}")
    if q == "q1" and not instruction:
        raise ConfigError("physics question Q1 needs the task instruction")
    if q != "q1" and not object:
        raise ConfigError(f"physics question {question} needs the object name")
    fields = {"instruction": instruction} if q == "q1" else {"object": object}
    return system, fill(sections[q], **fields)
