"""Each real backend against a fake server on 127.0.0.1: request shape, retries, timeouts, repairs, errors."""

from __future__ import annotations

import base64
import io
import json
import logging
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
from PIL import Image

from simpact.errors import ConfigError, VLMError
from simpact.vlm import RetryPolicy, complete_validated, get
from simpact.vlm.cache import CachedBackend
from simpact.vlm.protocol import VLMRequest
from simpact.vlm.schemas import SampleProposalSetWire, action_validator, strict_json_schema, to_proposal_set

from .fakeserver import Canned

FAST = RetryPolicy(max_retries=3, backoff_initial_s=0.001, backoff_max_s=0.002, jitter=0.0, max_repairs=2)
VALID = json.dumps(
    {
        "action_proposals": [
            {
                "description": "push it",
                "action_sequence": [
                    {
                        "type": "PUSH",
                        "delta_x": 0.05,
                        "delta_y": 0.0,
                        "delta_z": None,
                        "delta_yaw": None,
                        "width": None,
                        "reasoning": "towards the goal",
                    }
                ],
            }
        ]
    }
)
BAD_PRIMITIVE = json.dumps(
    {"action_proposals": [{"description": "x", "action_sequence": [{"type": "JUMP", "reasoning": ""}]}]}
)
TRUNCATED = VALID[: len(VALID) // 2]


def _png_size(data_b64: str) -> tuple[int, int]:
    data_b64 += "=" * (-len(data_b64) % 4)  # google-genai sends url-safe base64 without padding
    return Image.open(io.BytesIO(base64.urlsafe_b64decode(data_b64.replace("+", "-").replace("/", "_")))).size


@dataclass
class Adapter:
    name: str
    key_var: str
    key: str
    base_url: Callable[[str], str]
    ok: Callable[[str], Any]
    error: Callable[[int, str], Any]
    check: Callable[[Any, VLMRequest, str], None]  # (recorded request, request sent, key)
    user_text: Callable[[Any], str]  # the user text of a recorded request


# ---- OpenAI ------------------------------------------------------------------------------------------------
def _openai_ok(text: str) -> dict:
    return {
        "id": "c1",
        "object": "chat.completion",
        "created": 0,
        "model": "gpt-test",
        "choices": [{"index": 0, "message": {"role": "assistant", "content": text}, "finish_reason": "stop"}],
        "usage": {"prompt_tokens": 100, "completion_tokens": 20, "total_tokens": 120},
    }


def _openai_check(rec, request, key) -> None:
    assert rec.path == "/v1/chat/completions"
    assert rec.headers["authorization"] == f"Bearer {key}"
    b = rec.body
    assert b["model"] == "gpt-test"
    assert b["messages"][0] == {"role": "system", "content": request.system}
    parts = b["messages"][1]["content"]
    imgs = [p for p in parts if p["type"] == "image_url"]
    assert len(imgs) == 1 and imgs[0]["image_url"]["url"].startswith("data:image/png;base64,")
    assert _png_size(imgs[0]["image_url"]["url"].split(",", 1)[1]) == (64, 48)  # 400x300 downscaled to 64
    assert {"type": "text", "text": "Image fig_0.png:"} in parts
    rf = b["response_format"]
    assert rf["type"] == "json_schema" and rf["json_schema"]["strict"] is True
    assert rf["json_schema"]["schema"] == strict_json_schema(SampleProposalSetWire)
    assert b["max_tokens"] == request.max_output_tokens


OPENAI = Adapter(
    "openai",
    "OPENAI_API_KEY",
    "sk-test-OPENAI-0123456789",
    lambda u: u + "/v1",
    _openai_ok,
    lambda status, msg: {"error": {"message": msg, "type": "err", "code": str(status)}},
    _openai_check,
    lambda rec: next(p["text"] for p in rec.body["messages"][1]["content"] if p["type"] == "text"),
)


# ---- Anthropic ---------------------------------------------------------------------------------------------
def _anthropic_ok(text: str) -> dict:
    try:
        block = {"type": "tool_use", "id": "toolu_1", "name": "answer", "input": json.loads(text)}
        if not isinstance(block["input"], dict):
            raise ValueError
    except ValueError:
        block = {"type": "text", "text": text}  # the model did not call the tool (e.g. truncated output)
    return {
        "id": "msg_1",
        "type": "message",
        "role": "assistant",
        "model": "claude-test",
        "content": [block],
        "stop_reason": "end_turn",
        "stop_sequence": None,
        "usage": {"input_tokens": 100, "output_tokens": 20},
    }


def _anthropic_check(rec, request, key) -> None:
    assert rec.path == "/v1/messages"
    # anthropic 2.x sends the key as a bearer token; older releases used x-api-key
    assert key in (rec.headers.get("x-api-key"), rec.headers.get("authorization", "").removeprefix("Bearer "))
    assert "anthropic-version" in rec.headers
    b = rec.body
    assert b["model"] == "claude-test" and b["system"] == request.system
    assert b["max_tokens"] == request.max_output_tokens
    content = b["messages"][0]["content"]
    imgs = [p for p in content if p["type"] == "image"]
    assert len(imgs) == 1 and imgs[0]["source"]["type"] == "base64" and imgs[0]["source"]["media_type"] == "image/png"
    assert _png_size(imgs[0]["source"]["data"]) == (64, 48)
    assert b["tools"][0]["input_schema"] == strict_json_schema(SampleProposalSetWire)
    assert b["tool_choice"] == {"type": "tool", "name": "answer"}


ANTHROPIC = Adapter(
    "anthropic",
    "ANTHROPIC_API_KEY",
    "sk-ant-test-0123456789",
    lambda u: u,
    _anthropic_ok,
    lambda status, msg: {"type": "error", "error": {"type": "api_error", "message": msg}},
    _anthropic_check,
    lambda rec: rec.body["messages"][0]["content"][-1]["text"],
)


# ---- Gemini ------------------------------------------------------------------------------------------------
def _gemini_ok(text: str) -> dict:
    return {
        "candidates": [{"content": {"parts": [{"text": text}], "role": "model"}, "finishReason": "STOP"}],
        "usageMetadata": {"promptTokenCount": 100, "candidatesTokenCount": 20},
        "modelVersion": "gemini-test",
    }


def _gemini_check(rec, request, key) -> None:
    assert rec.path.endswith("/models/gemini-test:generateContent")
    assert rec.headers["x-goog-api-key"] == key
    b = rec.body
    assert b["systemInstruction"]["parts"][0]["text"] == request.system
    parts = b["contents"][0]["parts"]
    imgs = [p["inlineData"] for p in parts if "inlineData" in p]
    assert len(imgs) == 1 and imgs[0]["mime_type" if "mime_type" in imgs[0] else "mimeType"] == "image/png"
    assert _png_size(imgs[0]["data"]) == (64, 48)
    cfg = b["generationConfig"]
    assert cfg["responseMimeType"] == "application/json"
    assert cfg["responseJsonSchema"] == strict_json_schema(SampleProposalSetWire)
    assert cfg["maxOutputTokens"] == request.max_output_tokens


GEMINI = Adapter(
    "gemini",
    "GEMINI_API_KEY",
    "gm-test-GEMINI-0123456789",
    lambda u: u,
    _gemini_ok,
    lambda status, msg: {"error": {"code": status, "message": msg, "status": "UNAVAILABLE"}},
    _gemini_check,
    lambda rec: rec.body["contents"][0]["parts"][-1]["text"],
)

ADAPTERS = [OPENAI, ANTHROPIC, GEMINI]
MODELS = {"openai": "gpt-test", "anthropic": "claude-test", "gemini": "gemini-test"}


@pytest.fixture(params=ADAPTERS, ids=lambda a: a.name)
def adapter(request, monkeypatch):
    a: Adapter = request.param
    monkeypatch.setenv(a.key_var, a.key)
    return a


def _backend(adapter: Adapter, server, **opts):
    opts.setdefault("timeout_s", 5.0)
    return get(
        f"{adapter.name}:{MODELS[adapter.name]}", base_url=adapter.base_url(server.url), image_max_side_px=64, **opts
    )


def _request() -> VLMRequest:
    img = np.zeros((300, 400, 3), np.uint8)
    img[:, :200] = (200, 30, 30)
    return VLMRequest(
        role="sample",
        system="You are a planner.",
        text="Push the box 5 cm along +x.",
        images=(img,),
        image_names=("fig_0.png",),
        schema=SampleProposalSetWire,
    )


def test_each_backend_sends_model_images_schema_and_key_and_parses_the_reply(adapter, server, sleeps):
    """One call: path, model, auth header, downscaled PNG image and strict schema are sent; the reply validates."""
    server.queue = [Canned(200, adapter.ok(VALID))]
    req = _request()
    reply = complete_validated(_backend(adapter, server), req, validate=action_validator("sample"), policy=FAST)
    assert len(server.requests) == 1
    adapter.check(server.requests[0], req, adapter.key)
    assert (reply.input_tokens, reply.output_tokens) == (100, 20)
    ps = to_proposal_set(reply.parsed)
    assert ps.action_proposals[0].action_sequence[0].delta_x == pytest.approx(0.05)
    assert sleeps == []


def test_a_429_is_retried_after_its_retry_after_delay(adapter, server, sleeps):
    """429 with Retry-After: 0.5 then success: two HTTP requests, one backoff of at least 0.5 s."""
    server.queue = [
        Canned(429, adapter.error(429, "rate limited"), headers={"retry-after": "0.5"}),
        Canned(200, adapter.ok(VALID)),
    ]
    reply = complete_validated(_backend(adapter, server), _request(), policy=FAST)
    assert len(server.requests) == 2 and len(sleeps) == 1
    assert 0.5 <= sleeps[0] <= 1.0
    assert reply.parsed is not None


def test_5xx_is_retried_and_persistent_5xx_becomes_a_vlm_error(adapter, server, sleeps):
    """503 then success is one retry; a server that keeps failing costs max_retries + 1 requests, then VLMError."""
    server.queue = [Canned(503, adapter.error(503, "overloaded")), Canned(200, adapter.ok(VALID))]
    complete_validated(_backend(adapter, server), _request(), policy=FAST)
    assert len(server.requests) == 2
    server.requests.clear()
    server.queue = [Canned(500, adapter.error(500, "boom"))]
    with pytest.raises(VLMError, match="HTTP 500") as ei:
        complete_validated(_backend(adapter, server), _request(), policy=FAST)
    assert len(server.requests) == FAST.max_retries + 1
    assert ei.value.raw_text is None
    assert sleeps == pytest.approx([0.001, 0.001, 0.002, 0.002])  # exponential, capped at backoff_max_s


def test_a_client_timeout_is_retried_then_succeeds(adapter, server, sleeps):
    """The server sleeps past the client timeout once: the SDK's timeout exception is classified and retried."""
    server.queue = [Canned(200, adapter.ok(VALID), delay_s=1.0), Canned(200, adapter.ok(VALID))]
    reply = complete_validated(_backend(adapter, server, timeout_s=0.25), _request(), policy=FAST)
    assert len(server.requests) == 2 and len(sleeps) == 1 and reply.parsed is not None


def test_a_timeout_without_retries_left_is_a_vlm_error_naming_the_timeout(adapter, server, sleeps):
    """With max_retries=0 a timeout is reported as a VLMError saying 'timeout'."""
    server.queue = [Canned(200, adapter.ok(VALID), delay_s=1.0)]
    with pytest.raises(VLMError, match="timeout"):
        complete_validated(
            _backend(adapter, server, timeout_s=0.2), _request(), policy=FAST.model_copy(update={"max_retries": 0})
        )


def test_truncated_json_is_repaired_with_the_error_and_the_bad_output_quoted(adapter, server, sleeps):
    """Half a JSON object, then valid JSON: the second request quotes the parse error and the truncated text."""
    server.queue = [Canned(200, adapter.ok(TRUNCATED)), Canned(200, adapter.ok(VALID))]
    reply = complete_validated(_backend(adapter, server), _request(), policy=FAST)
    assert len(server.requests) == 2
    repair_text = adapter.user_text(server.requests[1])
    assert "truncated or not JSON" in repair_text and TRUNCATED in repair_text
    assert reply.input_tokens == 200  # tokens sum over both calls
    assert to_proposal_set(reply.parsed).action_proposals[0].description == "push it"


def test_an_unknown_primitive_is_repaired(adapter, server, sleeps):
    """Valid JSON with type 'JUMP' fails the schema; the re-ask names the allowed types; the next answer wins."""
    server.queue = [Canned(200, adapter.ok(BAD_PRIMITIVE)), Canned(200, adapter.ok(VALID))]
    reply = complete_validated(_backend(adapter, server), _request(), validate=action_validator("sample"), policy=FAST)
    repair_text = adapter.user_text(server.requests[1])
    assert "JUMP" in repair_text and "PUSH" in repair_text
    assert reply.parsed is not None


def test_persistent_garbage_is_a_vlm_error_that_keeps_the_raw_text(adapter, server, sleeps):
    """Garbage every time: max_repairs + 1 calls, then VLMError with raw_text = the last answer."""
    server.queue = [Canned(200, adapter.ok("I cannot help with that."))]
    with pytest.raises(VLMError) as ei:
        complete_validated(_backend(adapter, server), _request(), policy=FAST)
    assert len(server.requests) == FAST.max_repairs + 1
    assert ei.value.raw_text == "I cannot help with that."


def test_an_auth_error_is_not_retried_and_the_key_never_leaks(adapter, server, sleeps, caplog):
    """A 401 whose body echoes the key: no retry, and the key is in no log record, message or traceback."""
    caplog.set_level(logging.DEBUG)
    server.queue = [Canned(401, adapter.error(401, f"invalid key {adapter.key}"))]
    with pytest.raises(VLMError, match="HTTP 401") as ei:
        complete_validated(_backend(adapter, server), _request(), policy=FAST)
    assert len(server.requests) == 1 and sleeps == []
    tb = "".join(traceback.format_exception(ei.value))
    assert adapter.key not in tb and adapter.key not in str(ei.value) and "***" in str(ei.value)
    assert adapter.key not in caplog.text
    assert adapter.key not in repr(_backend(adapter, server))


def test_the_key_never_appears_in_logs_over_retries_and_repairs(adapter, server, sleeps, caplog):
    """Retries, a repair and success at DEBUG level: no log line carries the key."""
    caplog.set_level(logging.DEBUG)
    server.queue = [
        Canned(503, adapter.error(503, "x")),
        Canned(200, adapter.ok(TRUNCATED)),
        Canned(200, adapter.ok(VALID)),
    ]
    complete_validated(_backend(adapter, server), _request(), policy=FAST)
    assert "simpact.vlm" in caplog.text or any(r.name == "simpact.vlm" for r in caplog.records)
    assert adapter.key not in caplog.text


def test_a_missing_key_names_the_environment_variable(adapter, monkeypatch):
    """No key in the environment: a ConfigError naming the variable to set."""
    monkeypatch.delenv(adapter.key_var)
    with pytest.raises(ConfigError, match=adapter.key_var):
        get(adapter.name, base_url="https://example.invalid")


def test_a_cached_backend_answers_a_repeated_request_without_http(adapter, server, sleeps, tmp_path):
    """Second identical request: served from the cache directory, no new HTTP request."""
    server.queue = [Canned(200, adapter.ok(VALID))]
    cached = CachedBackend(_backend(adapter, server), tmp_path / "cache")
    r1 = complete_validated(cached, _request(), policy=FAST)
    r2 = complete_validated(cached, _request(), policy=FAST)
    assert len(server.requests) == 1 and cached.hits == 1 and r2.text == r1.text
    assert adapter.key not in "".join(p.read_text() for p in (tmp_path / "cache").rglob("*.json"))


def test_openai_json_object_mode_and_local_server_without_key(server, sleeps):
    """structured='json_object' sends JSON mode; a loopback base_url needs no OPENAI_API_KEY (placeholder sent)."""
    server.queue = [Canned(200, _openai_ok(VALID))]
    b = get("openai:llama3", base_url=server.url + "/v1", structured="json_object")
    complete_validated(b, _request(), policy=FAST)
    rec = server.requests[0]
    assert rec.body["response_format"] == {"type": "json_object"}
    assert rec.headers["authorization"] == "Bearer not-needed"


def test_an_unknown_option_fails_loudly():
    """A misspelt option is a ConfigError (closed options model)."""
    with pytest.raises(ConfigError, match="temprature"):
        get("openai", base_url="http://127.0.0.1:9/v1", temprature=0.2)


def test_gemini_response_schema_mode_sends_the_openapi_subset(server, sleeps, monkeypatch):
    """structured='response_schema' sends responseSchema without additionalProperties for every role schema."""
    from simpact.vlm.schemas import PHYSICS_SCHEMAS, ROLE_SCHEMAS

    monkeypatch.setenv(GEMINI.key_var, GEMINI.key)
    b = get("gemini:gemini-test", base_url=server.url, structured="response_schema")
    for schema in [*ROLE_SCHEMAS.values(), *PHYSICS_SCHEMAS.values()]:
        server.queue = [Canned(200, _gemini_ok("{}"))]
        b.complete(VLMRequest(role="judge", system="s", text="t", schema=schema))
        cfg = server.requests[-1].body["generationConfig"]
        assert "responseSchema" in cfg and "responseJsonSchema" not in cfg
        assert "additionalProperties" not in json.dumps(cfg)
