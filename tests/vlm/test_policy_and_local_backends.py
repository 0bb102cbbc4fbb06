"""The failure policy with the scripted backend; the manual, replay and cache backends; parser properties."""

from __future__ import annotations

import json
import threading
import time

import httpx
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from simpact.actions.parse import parse_proposals
from simpact.actions.primitives import ProposalSet
from simpact.errors import ActionParseError, ConfigError, ReplayMismatch, VLMError
from simpact.vlm import RetryPolicy, classify, complete_validated, get
from simpact.vlm.backends.replay import RecordingBackend, ReplayBackend
from simpact.vlm.backends.scripted import ScriptedBackend
from simpact.vlm.cache import CachedBackend, request_key
from simpact.vlm.policy import backoff_s
from simpact.vlm.protocol import VLMRequest
from simpact.vlm.schemas import JudgeWire, SampleProposalSetWire, action_validator

FAST = RetryPolicy(max_retries=2, backoff_initial_s=0.001, backoff_max_s=0.001, jitter=0.0, max_repairs=2)
VALID = '{"action_proposals": [{"description": "d", "action_sequence": [{"type": "LIFT", "delta_z": 0.05}]}]}'


def _req(**kw) -> VLMRequest:
    return VLMRequest(role="sample", system="sys", text="task", schema=SampleProposalSetWire, **kw)


def test_a_fenced_answer_in_prose_is_accepted(sleeps):
    """```json fences inside prose are extracted and validated on the first try."""
    b = ScriptedBackend([f"Sure! Here is the plan:\n```json\n{VALID}\n```\nGood luck."])
    r = complete_validated(b, _req(), policy=FAST)
    assert r.parsed.action_proposals[0].action_sequence[0].type == "LIFT" and len(b.requests) == 1


def test_transport_errors_of_plain_python_are_classified():
    """TimeoutError and ConnectionError retry; ValueError is fatal; httpx errors classify without an SDK."""
    assert classify(TimeoutError()).retryable and classify(ConnectionRefusedError()).retryable
    assert not classify(ValueError("x")).retryable
    assert classify(httpx.ReadTimeout("t")).reason == "timeout"
    assert classify(httpx.ConnectError("c")).reason == "connection error"
    resp = httpx.Response(429, headers={"retry-after": "7"}, request=httpx.Request("POST", "http://127.0.0.1/"))
    f = classify(httpx.HTTPStatusError("x", request=resp.request, response=resp))
    assert f.retryable and f.status == 429 and f.retry_after_s == 7.0
    resp = httpx.Response(400, request=httpx.Request("POST", "http://127.0.0.1/"))
    assert not classify(httpx.HTTPStatusError("x", request=resp.request, response=resp)).retryable


def test_backoff_grows_exponentially_is_capped_and_jittered():
    """delay_n = min(max, initial * 2^n) * (1 +- jitter), and never below a (capped) Retry-After."""
    p = RetryPolicy(backoff_initial_s=1.0, backoff_max_s=5.0, jitter=0.0, retry_after_max_s=10.0)
    assert [backoff_s(n, p) for n in range(5)] == [1.0, 2.0, 4.0, 5.0, 5.0]
    assert backoff_s(0, p, retry_after_s=30.0) == 10.0
    pj = p.model_copy(update={"jitter": 0.25})
    ds = [backoff_s(2, pj) for _ in range(200)]
    assert 3.0 <= min(ds) and max(ds) <= 5.0 and max(ds) - min(ds) > 0.5


def test_a_retryable_exception_from_any_backend_is_retried(sleeps):
    """The same policy retries a scripted backend's TimeoutError, then returns the answer."""
    b = ScriptedBackend([TimeoutError("slow"), ConnectionResetError("reset"), VALID])
    r = complete_validated(b, _req(), policy=FAST)
    assert len(b.requests) == 3 and len(sleeps) == 2 and r.parsed is not None


def test_a_fatal_exception_is_wrapped_without_retry(sleeps):
    """A non-transport exception from the backend becomes VLMError at once."""
    b = ScriptedBackend([RuntimeError("bug in server"), VALID])
    with pytest.raises(VLMError, match="RuntimeError"):
        complete_validated(b, _req(), policy=FAST)
    assert len(b.requests) == 1 and sleeps == []


def test_a_validate_hook_violation_is_repaired_with_its_message(sleeps):
    """The hook's ActionError text is quoted in the re-ask, which then succeeds."""
    high = '{"action_proposals": [{"action_sequence": [{"type": "GRASP", "width": 0.5}]}]}'
    b = ScriptedBackend([high, VALID])
    r = complete_validated(b, _req(), validate=action_validator("sample"), policy=FAST)
    assert "less than or equal to 0.1" in b.requests[1].text and high in b.requests[1].text
    assert b.requests[1].context["repair"]["attempt"] == 1 and r.parsed is not None


def test_repairs_are_bounded_by_max_repairs(sleeps):
    """max_repairs=0 makes one call only; the VLMError keeps the raw text."""
    b = ScriptedBackend(["nope"], cycle=True)
    with pytest.raises(VLMError) as ei:
        complete_validated(b, _req(), policy=FAST.model_copy(update={"max_repairs": 0}))
    assert len(b.requests) == 1 and ei.value.raw_text == "nope"


def test_config_errors_surface_as_themselves(sleeps):
    """A SimpactError that is no VLMError (e.g. a missing key at call time) is not retried or wrapped."""
    b = ScriptedBackend([ConfigError("set FOO_API_KEY")])
    with pytest.raises(ConfigError, match="FOO_API_KEY"):
        complete_validated(b, _req(), policy=FAST)


def test_the_backends_max_retries_option_sets_the_default_policy(sleeps):
    """Without an explicit policy, backend.options.max_retries bounds the retries."""
    b = ScriptedBackend([TimeoutError()] * 5 + [VALID])
    b.options = type("O", (), {"max_retries": 1})()
    with pytest.raises(VLMError, match="2 attempt"):
        complete_validated(b, _req())
    assert len(b.requests) == 2 and len(sleeps) == 1


# ---- manual -------------------------------------------------------------------------------------------------
def test_the_manual_backend_writes_the_request_and_reads_a_reply_file(tmp_path, sleeps):
    """req_0001 holds prompt.md, the PNG, schema.json and request.json; a thread's reply.json is the answer."""
    b = get("manual", directory=tmp_path, poll_s=0.02, timeout_s=10)
    img = np.full((40, 60, 3), 128, np.uint8)
    req = VLMRequest(
        role="judge",
        system="SYS",
        text="Did it work?",
        images=(img,),
        image_names=("fig_0.png",),
        schema=JudgeWire,
        context={"task": "push"},
    )
    seen = {}

    def person():
        folder = tmp_path / "req_0001"
        for _ in range(400):
            if (folder / "request.json").exists():
                break
            time.sleep(0.01)
        seen["files"] = sorted(p.name for p in folder.iterdir())
        seen["prompt"] = (folder / "prompt.md").read_text()
        (folder / "reply.json").write_text('{"reasoning": "box moved", "success": true, "score": 0.9}')

    t = threading.Thread(target=person)
    t.start()
    r = complete_validated(b, req, policy=FAST)
    t.join()
    assert seen["files"] == ["fig_0.png", "prompt.md", "request.json", "schema.json"]
    assert "SYS" in seen["prompt"] and "Did it work?" in seen["prompt"] and "fig_0.png" in seen["prompt"]
    assert json.loads((tmp_path / "req_0001" / "request.json").read_text())["context"] == {"task": "push"}
    assert r.parsed.success is True and r.parsed.score == pytest.approx(0.9)


def test_the_manual_backend_says_which_repetition_of_an_identical_request_it_is(tmp_path):
    """Two identical sampling requests differ only in ``repeat``: the person answering is told, so the second gets
    different plans and a re-run can be answered the same way."""
    b = get("manual", directory=tmp_path, poll_s=0.02, timeout_s=10)
    first = b.write_request(VLMRequest(role="sample", system="S", text="Propose 2 plans."))
    second = b.write_request(VLMRequest(role="sample", system="S", text="Propose 2 plans.", repeat=1))
    assert json.loads((first / "request.json").read_text())["repeat"] == 0
    assert json.loads((second / "request.json").read_text())["repeat"] == 1
    assert "repetition" not in (first / "prompt.md").read_text()
    assert "repetition 1" in (second / "prompt.md").read_text()


def test_the_manual_backend_times_out_with_the_folder_named(tmp_path, sleeps):
    """No reply file within timeout_s: VLMError naming req_0001."""
    b = get("manual", directory=tmp_path, poll_s=0.01, timeout_s=0.05)
    with pytest.raises(VLMError, match="req_0001"):
        complete_validated(b, _req(), policy=FAST)


# ---- replay and cache -------------------------------------------------------------------------------------
def test_a_recorded_transcript_replays_and_unknown_requests_fail_clearly(tmp_path, sleeps):
    """RecordingBackend writes JSONL with the prompt; ReplayBackend answers the same requests and stops at a
    request it does not hold, naming its role (never absorbed as a failed call)."""
    path = tmp_path / "t.jsonl"
    rec = RecordingBackend(ScriptedBackend(["not json", VALID]), path)
    r1 = complete_validated(rec, _req(), policy=FAST)  # one repair: two exchanges recorded
    assert len(path.read_text().splitlines()) == 2
    line = json.loads(path.read_text().splitlines()[0])
    assert set(line) == {"key", "role", "model", "text", "request"} and line["key"] == request_key(_req())
    assert line["request"]["text"] == _req().text
    replay = get("replay", transcript=path)
    r2 = complete_validated(replay, _req(), policy=FAST)
    assert r2.text == r1.text
    with pytest.raises(ReplayMismatch, match="no 'judge' request at all"):
        complete_validated(replay, VLMRequest(role="judge", system="s", text="other"), policy=FAST)


def _recorded(tmp_path, request: VLMRequest, answers: int = 1):
    path = tmp_path / "t.jsonl"
    rec = RecordingBackend(ScriptedBackend([VALID] * answers), path)
    for _ in range(answers):
        rec.complete(request)
    return path


def test_a_changed_prompt_line_is_quoted_with_the_recorded_one_and_the_fix(tmp_path):
    """The mismatch names the closest recorded request of the role, quotes the changed line both ways, and says
    how to re-record."""
    base = VLMRequest(role="sample", system="You plan.\nBe brief.", text="scene:\nbox at 0.50 m\ngo")
    path = _recorded(tmp_path, base)
    changed = VLMRequest(role="sample", system=base.system, text="scene:\nbox at 0.52 m\ngo")
    with pytest.raises(ReplayMismatch) as e:
        ReplayBackend(path, rerecord="simpact demo X --vlm manual").complete(changed)
    msg = str(e.value)
    assert "'sample'" in msg and "line 1" in msg and "differs at line 2" in msg
    assert "'box at 0.50 m'" in msg and "'box at 0.52 m'" in msg and "simpact demo X --vlm manual" in msg


def test_a_request_differing_only_in_an_image_says_so(tmp_path):
    """Identical prompt texts with another image: the message says only images differ and names the figure."""
    img = np.zeros((4, 4, 3), np.uint8)
    base = VLMRequest(role="judge", system="s", text="t", images=(img,), image_names=("fig_0.png",))
    path = _recorded(tmp_path, base)
    img2 = img.copy()
    img2[1, 1, 1] = 9
    with pytest.raises(ReplayMismatch, match=r"identical; only images differ \(fig_0.png\)"):
        ReplayBackend(path).complete(
            VLMRequest(role="judge", system="s", text="t", images=(img2,), image_names=("fig_0.png",))
        )


def test_a_request_asked_more_often_than_recorded_raises_unless_told_to_repeat(tmp_path):
    """Past the last recorded answer for a key the replay stops; repeat_last=True answers with the last one."""
    req = _req()
    path = _recorded(tmp_path, req, answers=2)
    strict = ReplayBackend(path)
    strict.complete(req)
    strict.complete(req)
    with pytest.raises(ReplayMismatch, match="recorded 2 time"):
        strict.complete(req)
    lenient = ReplayBackend(path, repeat_last=True)
    assert [lenient.complete(req).text for _ in range(3)] == [VALID] * 3


def test_an_old_transcript_without_prompts_still_replays_and_says_why_it_cannot_explain(tmp_path):
    """A transcript recorded before prompts were kept replays its keys; a miss says the prompt was not kept."""
    path = tmp_path / "old.jsonl"
    path.write_text(json.dumps({"key": request_key(_req()), "role": "sample", "model": "m", "text": VALID}) + "\n")
    assert ReplayBackend(path).complete(_req()).text == VALID
    with pytest.raises(ReplayMismatch, match="before transcripts kept the prompt"):
        ReplayBackend(path).complete(VLMRequest(role="sample", system="x", text="y"))


def test_request_keys_cover_text_images_schema_and_model():
    """Changing any hashed field changes the key; the role and context do not."""
    img = np.zeros((4, 4, 3), np.uint8)
    base = request_key(_req(images=(img,)), "gemini", "m")
    img2 = img.copy()
    img2[0, 0, 0] = 1
    assert request_key(_req(images=(img2,)), "gemini", "m") != base
    assert request_key(_req(images=(img,)), "gemini", "m2") != base
    assert (
        request_key(
            VLMRequest(role="sample", system="sys", text="task", images=(img,), schema=JudgeWire), "gemini", "m"
        )
        != base
    )
    assert (
        request_key(
            VLMRequest(
                role="verify", system="sys", text="task", images=(img,), schema=SampleProposalSetWire, context={"a": 1}
            ),
            "gemini",
            "m",
        )
        == base
    )


def test_the_cache_serves_hits_without_calling_the_inner_backend(tmp_path, sleeps):
    """A cached request never reaches the inner backend again, across wrapper instances."""
    inner = ScriptedBackend([VALID])
    complete_validated(CachedBackend(inner, tmp_path), _req(), policy=FAST)
    again = CachedBackend(inner, tmp_path)
    r = complete_validated(again, _req(), policy=FAST)
    assert len(inner.requests) == 1 and again.hits == 1 and r.input_tokens == 0 and r.parsed is not None


# ---- properties ---------------------------------------------------------------------------------------------
_json = st.recursive(
    st.none()
    | st.booleans()
    | st.integers()
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=8)
    | st.sampled_from(["PUSH", "LIFT", "GRASP", "move", "gripper_control", "type", "action_sequence"]),
    lambda children: (
        st.lists(children, max_size=4)
        | st.dictionaries(
            st.sampled_from(
                [
                    "type",
                    "delta_x",
                    "delta_z",
                    "width",
                    "action_sequence",
                    "action_proposals",
                    "description",
                    "reasoning",
                ]
            )
            | st.text(max_size=5),
            children,
            max_size=5,
        )
    ),
    max_leaves=25,
)


@settings(max_examples=300, deadline=None)
@given(_json)
def test_parse_proposals_returns_a_proposal_set_or_raises_action_parse_error(data):
    """Arbitrary JSON values: parse_proposals returns a ProposalSet or raises ActionParseError, nothing else."""
    try:
        out = parse_proposals(data)
    except ActionParseError:
        return
    assert isinstance(out, ProposalSet) and out.action_proposals


@settings(max_examples=150, deadline=None)
@given(st.one_of(_json.map(json.dumps), st.text(max_size=60)))
def test_nothing_the_model_returns_escapes_as_anything_but_vlm_error(text):
    """Arbitrary replies through complete_validated with the action hook: a valid reply or VLMError."""
    import simpact.vlm.policy as pol

    saved, pol._sleep = pol._sleep, (lambda s: None)
    try:
        b = ScriptedBackend([text], cycle=True)
        try:
            r = complete_validated(b, _req(), validate=action_validator("sample"), policy=FAST)
        except VLMError as exc:
            assert exc.raw_text == text
            return
        assert r.parsed is not None
    finally:
        pol._sleep = saved
