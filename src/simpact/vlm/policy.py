"""The one failure policy for every VLM backend.

``complete_validated`` = transport retries (exponential backoff with jitter on 408/409/429/5xx, timeouts and
connection errors, honouring Retry-After) + parse/validate/repair (JSON extraction incl. ``` fences, the
request's schema, an optional action-space hook; each failure re-asks with the error and the bad output quoted)
+ one typed error at the end (``VLMError`` keeping the last raw text; ``UnknownModelError`` naming the override
when the provider does not serve the model). Exceptions of the openai, anthropic and google-genai SDKs and of
httpx/httpx2/httpcore are classified here, and only here; backends let them raise.

Concurrent calls: a Retry-After (or Gemini's retryDelay) pauses every call to the same backend object until it
has passed, not only the call that received it, so a burst of concurrent calls backs off together.
"""

from __future__ import annotations

import dataclasses
import email.utils
import logging
import random
import re
import sys
import threading
import time
import weakref
from collections.abc import Callable
from typing import Any

from pydantic import BaseModel, Field, ValidationError

from simpact.actions.parse import extract_json
from simpact.core import stop
from simpact.core.types import Frozen
from simpact.errors import ActionError, SimpactError, UnknownModelError, VLMError
from simpact.vlm.backends._common import redact  # public here: run directories redact through the policy
from simpact.vlm.models import unknown_model_message
from simpact.vlm.protocol import VLMBackend, VLMReply, VLMRequest

log = logging.getLogger("simpact.vlm")

RETRYABLE_STATUS = frozenset({408, 409, 425, 429, 500, 502, 503, 504, 529})
_sleep = stop.sleep  # ends at once when the run is asked to stop; tests may patch this
_clock = time.monotonic
_pauses: weakref.WeakKeyDictionary[Any, float] = weakref.WeakKeyDictionary()  # backend -> no call before (clock)
_pauses_lock = threading.Lock()


class RetryPolicy(Frozen):
    """How often and how patiently to retry and repair. Tests use tiny backoffs."""

    max_retries: int = Field(4, ge=0)  # transport retries per model answer
    backoff_initial_s: float = Field(1.0, ge=0)
    backoff_multiplier: float = Field(2.0, ge=1)
    backoff_max_s: float = Field(30.0, ge=0)
    jitter: float = Field(0.25, ge=0, le=1)  # +-fraction of each delay, to spread synchronized clients
    retry_after_max_s: float = Field(120.0, ge=0)  # a longer Retry-After is capped to this
    max_repairs: int = Field(2, ge=0)  # re-asks after an invalid answer
    quote_max_chars: int = Field(4000, ge=100)  # of the bad answer, in the repair prompt


@dataclasses.dataclass(frozen=True)
class Failure:
    """A transport failure, classified."""

    retryable: bool
    reason: str  # e.g. "HTTP 429", "timeout", "connection error", "HTTP 401"
    status: int | None = None
    retry_after_s: float | None = None


# ---- classification ---------------------------------------------------------------------------------------
def _mod(name: str) -> Any:
    return sys.modules.get(name)  # an SDK that is not imported cannot have raised


def _isinstance(exc: BaseException, module: str, *names: str) -> bool:
    m = _mod(module)
    classes = tuple(c for c in (getattr(m, n, None) for n in names) if isinstance(c, type)) if m else ()
    return bool(classes) and isinstance(exc, classes)


def _status(exc: BaseException) -> int | None:
    for sdk in ("openai", "anthropic"):
        if _isinstance(exc, sdk, "APIStatusError"):
            return int(exc.status_code)  # type: ignore[attr-defined]
    if _isinstance(exc, "google.genai.errors", "APIError"):
        return int(exc.code) if getattr(exc, "code", None) else None  # type: ignore[attr-defined]
    for h in ("httpx", "httpx2"):
        if _isinstance(exc, h, "HTTPStatusError"):
            return int(exc.response.status_code)  # type: ignore[attr-defined]
    return None


def _headers(exc: BaseException) -> Any:
    resp = getattr(exc, "response", None)
    return getattr(resp, "headers", None)


def _parse_retry_after(value: str) -> float | None:
    value = value.strip()
    try:
        return max(0.0, float(value))
    except ValueError:
        pass
    try:
        when = email.utils.parsedate_to_datetime(value)
        return max(0.0, when.timestamp() - time.time())
    except (TypeError, ValueError, IndexError):
        return None


def _retry_after(exc: BaseException) -> float | None:
    headers = _headers(exc)
    if headers is not None:
        try:
            ms = headers.get("retry-after-ms")
            if ms:
                return max(0.0, float(ms) / 1000.0)
            ra = headers.get("retry-after")
            if ra:
                return _parse_retry_after(str(ra))
        except (AttributeError, TypeError, ValueError):
            pass
    # Gemini puts the delay in the error body: {"details": [{"@type": ".../RetryInfo", "retryDelay": "7s"}]}
    details = getattr(exc, "details", None)
    m = re.search(r"retryDelay['\"]?\s*:\s*['\"]([0-9.]+)s", str(details)) if details else None
    return float(m.group(1)) if m else None


def classify(exc: BaseException) -> Failure:
    """Retryable (429, 5xx, 408/409, timeouts, connection errors) or fatal (auth, bad request, anything else)."""
    status = _status(exc)
    if status is not None:
        return Failure(status in RETRYABLE_STATUS or status >= 500, f"HTTP {status}", status, _retry_after(exc))
    timeouts = [
        ("openai", "APITimeoutError"),
        ("anthropic", "APITimeoutError"),
        ("httpx", "TimeoutException"),
        ("httpx2", "TimeoutException"),
        ("httpcore", "TimeoutException"),
    ]
    if isinstance(exc, TimeoutError) or any(_isinstance(exc, m, n) for m, n in timeouts):
        return Failure(True, "timeout")
    connection = [
        ("openai", "APIConnectionError"),
        ("anthropic", "APIConnectionError"),
        ("httpx", "TransportError"),
        ("httpx2", "TransportError"),
        ("httpcore", "NetworkError"),
        ("httpcore", "RemoteProtocolError"),
        ("requests", "ConnectionError"),
    ]
    if isinstance(exc, ConnectionError) or any(_isinstance(exc, m, n) for m, n in connection):
        return Failure(True, "connection error")
    return Failure(False, type(exc).__name__)


def backoff_s(
    attempt: int, policy: RetryPolicy, retry_after_s: float | None = None, rng: random.Random | None = None
) -> float:
    """Delay before retry ``attempt`` (0-based): exponential with jitter, at least a (capped) Retry-After."""
    base = min(policy.backoff_max_s, policy.backoff_initial_s * policy.backoff_multiplier**attempt)
    r = (rng or random).uniform(-policy.jitter, policy.jitter)
    delay = base * (1.0 + r)
    if retry_after_s is not None:
        delay = max(delay, min(retry_after_s, policy.retry_after_max_s))
    return max(0.0, delay)


def _describe(exc: BaseException) -> str:
    return redact(f"{type(exc).__name__}: {exc}")[:1000]


# ---- transport retries ------------------------------------------------------------------------------------
def _pause_all(backend: Any, seconds: float) -> None:
    """No call to ``backend`` starts before ``seconds`` from now (a Retry-After seen by one concurrent call)."""
    with _pauses_lock:
        try:
            _pauses[backend] = max(_pauses.get(backend, 0.0), _clock() + seconds)
        except TypeError:  # a backend that cannot be weakly referenced only pauses its own call
            pass


def _wait_for_pause(backend: Any) -> None:
    with _pauses_lock:
        try:
            until = _pauses.get(backend, 0.0)
        except TypeError:
            until = 0.0
    if (left := until - _clock()) > 0:
        _sleep(left)


def complete_with_retries(backend: VLMBackend, request: VLMRequest, policy: RetryPolicy) -> VLMReply:
    """``backend.complete`` under the retry policy. Raises ``VLMError`` (fatal or retries exhausted)."""
    name = f"{getattr(backend, 'name', type(backend).__name__)}:{getattr(backend, 'model', '')}"
    for attempt in range(policy.max_retries + 1):
        if attempt == 0:
            _wait_for_pause(backend)  # a retry has already slept at least as long
        t0 = time.perf_counter()
        try:
            reply = backend.complete(request)
        except VLMError:
            raise
        except SimpactError:
            raise  # configuration problems (a missing key, a bad option) surface as themselves
        except Exception as exc:  # noqa: BLE001 - every transport failure is classified, then retried or wrapped
            f = classify(exc)
            what = _describe(exc)
            if f.retryable and attempt < policy.max_retries:
                delay = backoff_s(attempt, policy, f.retry_after_s)
                if f.retry_after_s is not None:
                    _pause_all(backend, delay)
                log.warning(
                    "VLM %s role=%s attempt %d failed (%s: %s); retrying in %.3fs",
                    name,
                    request.role,
                    attempt + 1,
                    f.reason,
                    what,
                    delay,
                )
                _sleep(delay)
                continue
            log.error(
                "VLM %s role=%s attempt %d failed (%s: %s); giving up", name, request.role, attempt + 1, f.reason, what
            )
            model_msg = unknown_model_message(
                str(getattr(backend, "name", "")), str(getattr(backend, "model", "")), f.status, what
            )
            if model_msg is not None:
                raise UnknownModelError(
                    f"VLM call to {name} failed: {f.reason}: {model_msg} ({what})", raw_text=None
                ) from None
            hint = (
                "retries exhausted; check the server, raise max_retries (--vlm-option max_retries=N) or timeout_s"
                if f.retryable
                else "not retryable; check the API key variable, the model name and the base URL"
            )
            raise VLMError(
                f"VLM call to {name} failed after {attempt + 1} attempt(s): {f.reason}: {what} ({hint})", raw_text=None
            ) from None  # the SDK exception may quote headers: not chained
        if not isinstance(reply, VLMReply) or not isinstance(reply.text, str):
            raise VLMError(f"VLM backend {name} returned {type(reply).__name__}, not a VLMReply with text")
        log.info(
            "VLM %s role=%s attempt %d ok in %.2fs (%d in / %d out tokens)",
            name,
            request.role,
            attempt + 1,
            time.perf_counter() - t0,
            reply.input_tokens,
            reply.output_tokens,
        )
        return reply
    raise AssertionError("unreachable")


# ---- parsing, validation and repair -----------------------------------------------------------------------
def parse_reply(text: str, schema: type[BaseModel] | None) -> Any:
    """The schema instance for ``text`` (or its JSON value when ``schema`` is None). Raises on any mismatch."""
    data = extract_json(text)
    return data if schema is None else schema.model_validate(data)


def _validation_message(exc: BaseException) -> str:
    if isinstance(exc, ValidationError):
        parts = []
        for e in exc.errors()[:12]:
            loc = ".".join(str(p) for p in e.get("loc", ())) or "(root)"
            parts.append(f"{loc}: {e.get('msg')} (got {str(e.get('input'))[:80]})")
        more = f"; and {exc.error_count() - 12} more" if exc.error_count() > 12 else ""
        return "the JSON does not match the required schema: " + "; ".join(parts) + more
    return str(exc) or type(exc).__name__


def repair_request(request: VLMRequest, bad_text: str, error: str, attempt: int, policy: RetryPolicy) -> VLMRequest:
    """The original request plus a repair section quoting the error and the model's invalid answer."""
    quoted = bad_text if len(bad_text) <= policy.quote_max_chars else bad_text[: policy.quote_max_chars] + " [...]"
    text = (
        f"{request.text}\n\n## Your previous answer was invalid (repair {attempt})\n"
        f"Error: {error}\n\nYour previous answer was:\n```\n{quoted}\n```\n"
        "Answer again with ONE complete JSON value that fixes this error and follows the output specification "
        "above. If the answer was cut off, keep the reasoning fields shorter."
    )
    ctx = {**dict(request.context), "repair": {"attempt": attempt, "error": error}}
    return dataclasses.replace(request, text=text, context=ctx)


def policy_for(backend: VLMBackend) -> RetryPolicy:
    """The default policy for ``backend``: its own ``options.max_retries`` if it has one."""
    opts = getattr(backend, "options", None)
    n = getattr(opts, "max_retries", None)
    return RetryPolicy(max_retries=n) if isinstance(n, int) else RetryPolicy()


def complete_validated(
    backend: VLMBackend,
    request: VLMRequest,
    *,
    validate: Callable[[Any], None] | None = None,
    policy: RetryPolicy | None = None,
) -> VLMReply:
    """Ask ``backend`` and return a reply whose ``parsed`` validates against ``request.schema`` and ``validate``.

    ``validate(parsed)`` gets the schema instance (the extracted JSON value when the request has no schema)
    and raises ``ActionError`` for action-space violations. The returned reply's token counts and latency
    sum over every call made, repairs and retries included. Raises ``VLMError`` (``raw_text`` = the last
    answer) when transport retries or repairs are exhausted; configuration errors surface as themselves.
    ``policy`` defaults to ``RetryPolicy(max_retries=backend.options.max_retries)``.
    """
    policy = policy or policy_for(backend)
    name = f"{getattr(backend, 'name', type(backend).__name__)}:{getattr(backend, 'model', '')}"
    req, tokens_in, tokens_out, latency, last_text, last_error = request, 0, 0, 0.0, None, ""
    for repair in range(policy.max_repairs + 1):
        try:
            reply = complete_with_retries(backend, req, policy)
        except VLMError as exc:
            raise type(exc)(str(exc), raw_text=last_text) from None
        tokens_in, tokens_out, latency = (
            tokens_in + reply.input_tokens,
            tokens_out + reply.output_tokens,
            latency + reply.latency_s,
        )
        last_text = reply.text
        try:
            parsed = parse_reply(reply.text, request.schema)
            if validate is not None:
                validate(parsed)
        except (
            ActionError,
            ValidationError,
            ValueError,
            TypeError,
            KeyError,
            IndexError,
            AttributeError,
            ArithmeticError,
            RecursionError,
        ) as exc:
            last_error = redact(_validation_message(exc))
            log.warning("VLM %s role=%s answer %d invalid: %s", name, request.role, repair + 1, last_error[:300])
            if repair < policy.max_repairs:
                req = repair_request(request, reply.text, last_error, repair + 1, policy)
            continue
        return dataclasses.replace(
            reply,
            parsed=parsed if isinstance(parsed, BaseModel) else None,
            input_tokens=tokens_in,
            output_tokens=tokens_out,
            latency_s=latency,
        )
    raise VLMError(
        f"VLM {name} gave no valid {request.role} answer after {policy.max_repairs} repair(s); last error: "
        f"{last_error[:500]}. Try a stronger model, a larger max_output_tokens, or inspect raw_text",
        raw_text=last_text,
    )
