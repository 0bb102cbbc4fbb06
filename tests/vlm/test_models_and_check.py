"""Current models: request shaping per model, a clear error for a model the provider does not serve, the price
table, token estimates, a Retry-After shared by concurrent calls, and `simpact vlm check` against a fake server."""

from __future__ import annotations

import json
import socket

import numpy as np
import pytest
from click.testing import CliRunner

from simpact.cli.main import main
from simpact.errors import UnknownModelError
from simpact.vlm import complete_validated, get
from simpact.vlm.models import DEFAULT_MODELS, request_shape, retired_since
from simpact.vlm.prices import estimate_input_tokens, load_prices, usage
from simpact.vlm.protocol import VLMReply, VLMRequest

from .fakeserver import Canned
from .test_backends_http import ANTHROPIC, FAST, GEMINI, OPENAI, VALID, _request

BY_NAME = {a.name: a for a in (OPENAI, ANTHROPIC, GEMINI)}


def _sent_temperature(rec, name: str):
    body = rec.body
    if name == "gemini":
        return body.get("generationConfig", {}).get("temperature")
    return body.get("temperature")


@pytest.mark.parametrize(
    ("name", "model", "sent"),
    [
        ("gemini", "gemini-3.8-flash", False),
        ("gemini", "gemini-3.6-flash-lite", False),
        ("gemini", "gemini-2.5-flash-lite", True),
        ("openai", "gpt-5-mini", False),
        ("openai", "gpt-4.1-mini", True),
        ("openai", "gemini-3.8-flash", False),
        ("anthropic", "claude-sonnet-4-5", False),
    ],
)
def test_sampling_parameters_are_sent_only_to_models_that_use_them(name, model, sent, server, sleeps, monkeypatch):
    """A temperature option reaches Gemini before 3.6 and OpenAI's non-reasoning models only (never Claude: the
    anthropic SDK takes none); the contents end with the user's turn (no prefill) on every backend."""
    a = BY_NAME[name]
    monkeypatch.setenv(a.key_var, a.key)
    server.queue = [Canned(200, a.ok(VALID))]
    be = get(f"{name}:{model}", base_url=a.base_url(server.url), timeout_s=5, image_max_side_px=64, temperature=0.4)
    complete_validated(be, _request(), policy=FAST)
    assert (_sent_temperature(server.requests[0], name) is not None) is sent
    body = server.requests[0].body
    last = (body.get("contents") or body.get("messages"))[-1]
    assert last["role"] == "user"


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("openai", "The model `old-model` does not exist or you do not have access to it."),
        ("gemini", "models/old-model is not found for API version v1beta, or is not supported for generateContent."),
        ("anthropic", "model: old-model"),
    ],
)
def test_a_model_the_provider_does_not_serve_fails_at_once_naming_the_override(
    name, message, server, sleeps, monkeypatch
):
    """HTTP 404 model-not-found in each provider's words: one request, no retry, an UnknownModelError that names
    --vlm NAME:MODEL and the default."""
    a = BY_NAME[name]
    monkeypatch.setenv(a.key_var, a.key)
    server.queue = [Canned(404, a.error(404, message))]
    be = get(f"{name}:old-model", base_url=a.base_url(server.url), timeout_s=5, image_max_side_px=64)
    with pytest.raises(UnknownModelError) as ei:
        complete_validated(be, _request(), policy=FAST)
    assert len(server.requests) == 1 and sleeps == []
    msg = str(ei.value)
    assert f"--vlm {name}:MODEL" in msg and DEFAULT_MODELS[name] in msg and "'old-model'" in msg


def test_the_retired_gemini_models_are_named_with_their_shutdown_date():
    """2.5 Pro and 2.5 Flash (and their dated previews) were shut down on 2026-12-01; 2.5 Flash-Lite was not."""
    assert retired_since("gemini-2.5-flash") == retired_since("gemini-2.5-pro-preview-05-06") == "2026-12-01"
    assert retired_since("gemini-2.5-flash-lite") is None and retired_since(DEFAULT_MODELS["gemini"]) is None
    assert request_shape(DEFAULT_MODELS["gemini"]).prefill is False


def test_costs_come_from_the_shipped_table_and_a_file_named_by_the_environment_overrides_it(tmp_path, monkeypatch):
    """gpt-5-mini at $0.25/$2.00 per Mtok; local servers and the offline stand-in are free; an unknown model is
    unpriced; SIMPACT_PRICES adds and replaces entries."""
    table = load_prices()
    p = table.price("openai", "gpt-5-mini")
    assert p.cost(1_000_000, 500_000) == pytest.approx(0.25 + 1.0)
    assert table.price("openai", "gpt-5-mini", "http://127.0.0.1:8000/v1").cost(10**6, 10**6) == 0.0
    assert table.price("offline", "offline-heuristic-v1").cost(10**6, 10**6) == 0.0
    assert table.price("openai", "my-own-model") is None
    f = tmp_path / "prices.json"
    f.write_text(
        json.dumps(
            {
                "models": {
                    "openai:my-own-*": {"input": 1.0, "output": 4.0},
                    "openai:gpt-5-mini*": {"input": 9.0, "output": 9.0},
                }
            }
        )
    )
    monkeypatch.setenv("SIMPACT_PRICES", str(f))
    table = load_prices()
    assert table.price("openai", "my-own-model").cost(10**6, 0) == pytest.approx(1.0)
    assert table.price("openai", "gpt-5-mini").cost(10**6, 0) == pytest.approx(9.0)


def test_tokens_are_estimated_only_when_the_backend_reports_none():
    """No usage: 4 characters a token plus 258 per started 768 px tile (a 1000 x 500 image has 2); reported
    usage is kept as is."""
    req = VLMRequest(role="judge", system="s" * 40, text="t" * 60, images=(np.zeros((500, 1000, 3), np.uint8),))
    assert estimate_input_tokens(req) == 25 + 2 * 258
    u = usage(req, VLMReply(text="x" * 41), None)
    assert (u.input_tokens, u.output_tokens, u.estimated, u.cost_usd) == (25 + 516, 11, True, None)
    u = usage(req, VLMReply(text="{}", input_tokens=7, output_tokens=3), load_prices().price("offline", "x"))
    assert (u.input_tokens, u.output_tokens, u.estimated, u.cost_usd) == (7, 3, False, 0.0)


def test_a_retry_after_pauses_the_next_call_to_the_same_backend(sleeps, server, monkeypatch):
    """A 429 with Retry-After 7 s: the call that got it waits 7 s, and a call starting right after on the same
    backend waits for the rest of that pause too instead of hitting the server at once."""
    monkeypatch.setenv(OPENAI.key_var, OPENAI.key)
    server.queue = [Canned(429, OPENAI.error(429, "slow down"), {"retry-after": "7"}), Canned(200, OPENAI.ok(VALID))]
    be = get("openai:gpt-test", base_url=OPENAI.base_url(server.url), timeout_s=5, image_max_side_px=64)
    complete_validated(be, _request(), policy=FAST)
    assert len(sleeps) == 1 and 7.0 <= sleeps[0] <= 7.5
    complete_validated(be, _request(), policy=FAST)
    assert len(sleeps) == 2 and 6.0 < sleeps[1] <= 7.5  # the pause is still running (the sleeps were not real)
    other = get("openai:gpt-test", base_url=OPENAI.base_url(server.url), timeout_s=5, image_max_side_px=64)
    complete_validated(other, _request(), policy=FAST)
    assert len(sleeps) == 2  # another backend object is not paused


def _check(*args: str):
    r = CliRunner().invoke(main, ["vlm", "check", *args, "--json"])
    return r.exit_code, json.loads(r.output.strip().splitlines()[-1])


def test_vlm_check_passes_against_a_working_server_and_reports_the_reply_time(server):
    """A schema-valid answer: exit 0, key not needed on loopback, the model that answered, structured output ok,
    one request carrying the strict schema."""
    server.queue = [Canned(200, OPENAI.ok(json.dumps({"ok": True, "sum": 5})))]
    code, d = _check("openai:gpt-test", "--base-url", server.url + "/v1")
    assert code == 0 and d["ok"] is True, d
    assert d["key"].startswith("not needed") and d["model"] == "ok (answered as gpt-test)"
    assert d["structured"].startswith("ok") and d["reply_s"] is not None and d["input_tokens"] == 100
    assert len(server.requests) == 1
    assert server.requests[0].body["response_format"]["json_schema"]["name"] == "CheckReply"


def test_vlm_check_says_which_part_fails(server):
    """Prose instead of JSON: structured output failed; a 404: the model is unknown, with the override named."""
    server.queue = [Canned(200, OPENAI.ok("Sure! The sum is five."))]
    code, d = _check("openai:gpt-test", "--base-url", server.url + "/v1")
    assert code == 1 and d["structured"].startswith("failed") and d["model"].startswith("ok")
    server.queue = [Canned(404, OPENAI.error(404, "The model `gpt-gone` does not exist"))]
    code, d = _check("openai:gpt-gone", "--base-url", server.url + "/v1")
    assert code == 1 and d["model"].startswith("unknown or retired") and "--vlm openai:MODEL" in d["message"]


def test_vlm_check_gives_up_at_its_timeout_without_retrying(server):
    """A server slower than --timeout: one request (no retry), a message saying the server could not be reached
    within the timeout."""
    server.queue = [Canned(200, OPENAI.ok("{}"), delay_s=3.0)]
    code, d = _check("openai:gpt-test", "--base-url", server.url + "/v1", "--timeout", "0.5")
    assert code == 1 and "cannot reach" in d["message"] and "within 0.5 s" in d["message"]
    assert len(server.requests) == 1


def test_a_timeout_given_as_a_backend_option_wins_over_the_timeout_flag(server):
    """``--vlm-option timeout_s=0.5`` (which once collided with --timeout and raised a TypeError) bounds the call."""
    server.queue = [Canned(200, OPENAI.ok("{}"), delay_s=3.0)]
    code, d = _check("openai:gpt-test", "--base-url", server.url + "/v1", "--vlm-option", "timeout_s=0.5")
    assert code == 1 and "within 0.5 s" in d["message"]


def test_vlm_check_of_an_unreachable_url_fails_with_a_clear_message():
    """Nothing listens on the port: a connection error naming the URL and what to check."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    url = f"http://127.0.0.1:{port}/v1"
    code, d = _check("openai:gpt-test", "--base-url", url)
    assert code == 1 and d["ok"] is False
    assert d["message"].startswith(f"cannot reach {url}") and "--base-url" in d["message"]


def test_vlm_check_without_a_key_says_which_variable_to_set():
    """The gemini backend with no key in the environment: the check names GEMINI_API_KEY and makes no call."""
    code, d = _check("gemini")
    assert code == 1 and "GEMINI_API_KEY" in d["key"] and "GEMINI_API_KEY" in d["message"]
