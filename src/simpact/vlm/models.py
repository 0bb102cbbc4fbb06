"""What simpact knows about the models providers serve: the default per backend, how to shape a request for a
given model, and how to explain a model the provider does not (or no longer) serve.

The facts, as of 2026-12-16 (docs/vlm.md, "Default models"):
- Gemini 2.5 Pro (the paper's model) and Gemini 2.5 Flash were shut down on 2026-12-01; 2.5 Flash-Lite remains.
  The generally available models are the gemini-3.x Flash family, gemini-3.8-flash since 2026-09; Pro is a
  preview.
- From Gemini 3.6 on, temperature, top-p and top-k are ignored, frequency and presence penalties are errors and a
  trailing model turn (prefill) is an error. The notes name the Flash models; every 3.6+ Gemini model is treated
  alike here, since leaving out a parameter a model ignores costs nothing.
- OpenAI's reasoning models (o-series, gpt-5 family) accept only the default temperature.
- The anthropic SDK 2.x (2.22 measured) has no temperature, top-p or top-k in ``messages.create``.
The OpenAI and Anthropic defaults could not be checked against the providers' lists on that date (no network
where this was written): they are the newest generally available models known then; override them with
``--vlm NAME:MODEL`` or ``SIMPACT_<BACKEND>_MODEL``. Proposal diversity never relies on temperature: the
sampling prompt asks for distinct plans.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

DEFAULT_MODELS: dict[str, str] = {
    "gemini": "gemini-3.8-flash",
    "openai": "gpt-5-mini",
    "anthropic": "claude-sonnet-4-5",
}

# Shut down by the provider (model name -> date); a request for one fails at the provider with a 404.
RETIRED: dict[str, str] = {"gemini-2.5-pro": "2026-12-01", "gemini-2.5-flash": "2026-12-01"}


@dataclass(frozen=True)
class RequestShape:
    """Which optional request parts a model accepts."""

    sampling: bool = True  # temperature (top-p, top-k) may be sent
    penalties: bool = True  # frequency/presence penalties may be sent (simpact sends none today)
    prefill: bool = True  # a trailing assistant/model turn may be sent (simpact sends none today)


_GEMINI = re.compile(r"(?:^|/)gemini-(\d+)(?:\.(\d+))?")
_OPENAI_REASONING = re.compile(r"^(?:o\d|gpt-5)")


def gemini_version(model: str) -> tuple[int, int] | None:
    """``"gemini-3.8-flash"`` -> ``(3, 8)``; ``"models/gemini-3-pro-preview"`` -> ``(3, 0)``; else None."""
    m = _GEMINI.search(model.lower())
    return (int(m.group(1)), int(m.group(2) or 0)) if m else None


def request_shape(model: str) -> RequestShape:
    """The request parts ``model`` accepts, by its name (whichever backend or endpoint carries it)."""
    name = model.strip().lower()
    v = gemini_version(name)
    if v is not None and v >= (3, 6):
        return RequestShape(sampling=False, penalties=False, prefill=False)
    if _OPENAI_REASONING.match(name) or name.startswith("claude"):
        return RequestShape(sampling=False, penalties=False)
    return RequestShape()


def retired_since(model: str) -> str | None:
    """The shutdown date of a retired model (its dated previews included, "flash-lite" is another model)."""
    name = model.strip().lower().removeprefix("models/")
    for base, date in RETIRED.items():
        if name == base or (name.startswith(base + "-") and not name.startswith(base + "-lite")):
            return date
    return None


_NOT_SERVED = re.compile(
    r"not found|does not exist|not supported|deprecated|retired|decommission|unknown|"
    r"no longer|invalid model|model_not_found|not_found",
    re.I,
)


def unknown_model_message(backend: str, model: str, status: int | None, detail: str) -> str | None:
    """A message naming the override when an HTTP error means the model is unknown or retired, else None.

    A 404 is that (Gemini: "models/X is not found ...", OpenAI: "model_not_found", Anthropic: "not_found_error:
    model: X") or a wrong URL path; a 400 counts only when its text says the model is not served."""
    about_model = bool(re.search(r"model", detail, re.I) and _NOT_SERVED.search(detail))
    if not (status == 404 or (status == 400 and about_model)):
        return None
    date = retired_since(model)
    why = f"was shut down on {date}" if date else "is unknown to the provider or retired"
    default = DEFAULT_MODELS.get(backend)
    pick = f" (the default is {default})" if default and default != model else ""
    url = (
        ""
        if about_model
        else " If the model name is right, check --base-url: an OpenAI-compatible server's URL usually ends in /v1."
    )
    return (
        f"model {model!r} {why}: choose a current one with --vlm {backend}:MODEL{pick} or "
        f"SIMPACT_{backend.upper()}_MODEL, and try it with `simpact vlm check {backend}:MODEL`.{url}"
    )
