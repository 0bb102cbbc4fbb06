"""``check(spec)``: one tiny schema-constrained call that tells whether a backend's key, model and structured
output work, and how long the model took to answer (``simpact vlm check NAME[:MODEL]``).

The call is made once, without retries or repairs, under a short timeout (``timeout_s``, default 20 s, applied
to every backend whose options have one), so an unreachable server fails within it.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from typing import Any

from simpact.core.types import Frozen
from simpact.errors import ConfigError, SimpactError
from simpact.vlm.backends._common import is_local_url, redact
from simpact.vlm.models import unknown_model_message
from simpact.vlm.policy import classify, parse_reply
from simpact.vlm.protocol import VLMRequest
from simpact.vlm.registry import get, parse_spec

KEY_VARS: dict[str, tuple[str, ...]] = {
    "gemini": ("GEMINI_API_KEY", "GOOGLE_API_KEY"),
    "openai": ("OPENAI_API_KEY",),
    "anthropic": ("ANTHROPIC_API_KEY",),
}


class CheckReply(Frozen):
    """The check's reply schema: 2 + 3 and a fixed flag."""

    ok: bool
    sum: int


CHECK_REQUEST = VLMRequest(
    role="check",
    system="You are a connection test. Answer with one JSON object only.",
    text='Reply with the JSON object {"ok": true, "sum": S} where S is 2 + 3.',
    schema=CheckReply,
    max_output_tokens=256,
    context={"check": True},
)


@dataclass(frozen=True)
class CheckResult:
    spec: str
    base_url: str | None
    ok: bool
    key: str  # where the key came from, "not needed ...", "missing ...", "rejected ..."
    model: str  # "ok (...)", "unknown or retired ...", "not reached"
    structured: str  # "ok ...", "failed ...", "not reached"
    reply_s: float | None
    message: str
    reply: str = ""
    input_tokens: int = 0
    output_tokens: int = 0

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def _key_source(name: str, base_url: str | None) -> str:
    import os

    for var in KEY_VARS.get(name, ()):
        if os.environ.get(var, "").strip():
            return f"found in {var}"
    if name not in KEY_VARS:
        return "not needed (no key for this backend)"
    if name == "openai" and is_local_url(base_url):
        return "not needed (local server)"
    return f"missing (set {' or '.join(KEY_VARS[name])})"


def _build(spec: str, timeout_s: float, options: dict[str, Any]):
    try:
        return get(spec, **{"timeout_s": timeout_s, **options})
    except ConfigError as exc:
        if "timeout_s" in options or "timeout_s" not in str(exc):
            raise
        return get(spec, **options)  # a backend without a timeout option


def check(spec: str, *, timeout_s: float = 20.0, **options: Any) -> CheckResult:
    """Build ``spec`` with ``options`` and make the one check call; never raises for what the server does."""
    name, _ = parse_spec(spec)
    base_url = options.get("base_url")
    key = _key_source(name, base_url)

    def result(ok: bool, msg: str, model: str = "not reached", structured: str = "not reached", **kw) -> CheckResult:
        return CheckResult(spec, base_url, ok, key, model, structured, kw.pop("reply_s", None), redact(msg), **kw)

    try:
        backend = _build(spec, timeout_s, options)
    except SimpactError as exc:
        return result(False, str(exc))
    model = getattr(backend, "model", "")
    t0 = time.perf_counter()
    try:
        reply = backend.complete(CHECK_REQUEST)
    except SimpactError as exc:
        return result(False, str(exc), reply_s=time.perf_counter() - t0)
    except Exception as exc:  # noqa: BLE001 - every failure becomes the check's answer
        dt = time.perf_counter() - t0
        f = classify(exc)
        what = redact(f"{type(exc).__name__}: {exc}")[:600]
        if f.status in (401, 403):
            return CheckResult(
                spec,
                base_url,
                False,
                f"rejected ({f.reason}; {key})",
                "not reached",
                "not reached",
                dt,
                f"the provider refused the key: {what}",
            )
        if (msg := unknown_model_message(name, model, f.status, what)) is not None:
            return result(False, f"{f.reason}: {msg} ({what})", model=f"unknown or retired ({model!r})", reply_s=dt)
        if f.status is None and f.reason in ("timeout", "connection error"):
            where = base_url or f"the {name} API"
            return result(
                False,
                f"cannot reach {where} within {timeout_s:g} s ({f.reason}: {what}): is the server "
                "running and --base-url right?",
                reply_s=dt,
            )
        return result(False, f"the call failed ({f.reason}): {what}", reply_s=dt)
    dt = time.perf_counter() - t0
    served = f"ok (answered as {reply.model or model})"
    tokens = {"input_tokens": reply.input_tokens, "output_tokens": reply.output_tokens}
    try:
        parsed = reply.parsed if isinstance(reply.parsed, CheckReply) else parse_reply(reply.text, CheckReply)
    except (ValueError, TypeError) as exc:
        why = str(exc).splitlines()[0][:300]
        return result(
            False,
            f"the reply does not follow the schema ({why}); try --vlm-option structured=... (docs/vlm.md)",
            model=served,
            structured=f"failed ({why})",
            reply_s=dt,
            reply=reply.text[:500],
            **tokens,
        )
    right = parsed.ok and parsed.sum == 5
    structured = "ok (a schema-valid reply)" + ("" if right else f", but the sum is {parsed.sum}, not 5")
    return result(
        True,
        "key, model and structured output work",
        model=served,
        structured=structured,
        reply_s=dt,
        reply=reply.text[:500],
        **tokens,
    )
