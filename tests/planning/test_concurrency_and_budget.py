"""The run's VLM: independent calls concurrent and bounded, identical questions asked once, perception's answers
reused after execution, tokens and cost per stage reported, and the call and cost limits stopping a run cleanly."""

from __future__ import annotations

import json
import threading

import pytest
from click.testing import CliRunner

from simpact.cli.main import main
from simpact.errors import ConfigError
from simpact.planning import PlannerConfig, plan
from simpact.planning.journal import JournaledBackend
from simpact.planning.memory import PerceptionMemory
from simpact.vlm.prices import estimate_input_tokens
from simpact.vlm.protocol import VLMReply, VLMRequest

from .helpers import RoleBackend, judge_from_state, opt_push, push

FAST = dict(workers=0, record={"width": 160, "height": 120})


class InFlight:
    """Wraps a backend; counts calls in flight, and with ``together=n`` holds calls of ``roles`` until n of them
    are in flight at once (a sequential schedule would break the barrier: the call then raises)."""

    def __init__(self, inner, together: int = 0, roles: tuple[str, ...] = ("sample",)):
        self.inner, self.name, self.model = inner, inner.name, inner.model
        self.now = self.most = 0
        self.roles = roles
        self._lock = threading.Lock()
        self._barrier = threading.Barrier(together, timeout=20) if together else None

    def complete(self, request: VLMRequest) -> VLMReply:
        with self._lock:
            self.now += 1
            self.most = max(self.most, self.now)
        try:
            if self._barrier is not None and request.role in self.roles:
                self._barrier.wait()
            with self._lock:
                return self.inner.complete(request)
        finally:
            with self._lock:
                self.now -= 1


def _backend(**kw) -> RoleBackend:
    return RoleBackend(
        {
            "sample": lambda r, n: json.dumps(
                {
                    "action_proposals": [
                        push(0.12, 0.12, f"high {r.context['call_index']}"),
                        push(0.21, 0.12 + 0.01 * r.context["call_index"], f"low {r.context['call_index']}"),
                    ]
                }
            ),
            "optimize": lambda r, n: json.dumps({"action_proposals": [opt_push(0.22, 0.15)]}),
            "judge": judge_from_state(),
        },
        **kw,
    )


def test_the_sampling_calls_are_in_flight_together_and_their_proposals_keep_the_call_order(
    scene, observation, tmp_path
):
    """K = 6 in 3 sampling calls that only answer once all 3 are in flight; the history and the numbered call
    folders still follow call 0, 1, 2."""
    be = InFlight(_backend(), together=3)
    r = plan(observation, vlm=be, config=PlannerConfig(k=6, k_max=6, **FAST), scene=scene, run_dir=tmp_path)
    assert be.most == 3 and not r.stopped
    assert [s.proposal.description for s in r.history] == ["high 0", "low 0", "high 1", "low 1", "high 2", "low 2"]
    folders = sorted((tmp_path / "calls").glob("*_sample"))
    assert [
        json.loads((d / "reply.json").read_text())["parsed"]["action_proposals"][0]["description"] for d in folders
    ] == ["high 0", "high 1", "high 2"]


def test_concurrency_one_asks_one_call_at_a_time(scene, observation):
    """concurrency=1: the same run, never two calls in flight."""
    be = InFlight(_backend())
    r = plan(observation, vlm=be, config=PlannerConfig(k=6, k_max=7, concurrency=1, **FAST), scene=scene)
    assert be.most == 1 and len(r.history) == 7


def test_the_initial_judges_run_together(scene, observation):
    """judge_initial: the K judges are independent, so all four are in flight at once."""
    be = InFlight(_backend(), together=4, roles=("judge",))
    r = plan(observation, vlm=be, config=PlannerConfig(k=4, k_max=4, judge_initial=True, **FAST), scene=scene)
    assert be.most == 4 and sum(1 for s in r.history if s.verdict is not None) == 4


def test_an_identical_request_is_answered_once_but_repeated_sampling_calls_are_not():
    """Two identical judge requests: one call, the second deduplicated; two sampling calls of one prompt with
    repeat 0 and 1: two calls."""
    inner = RoleBackend({"judge": lambda r, n: f'{{"success": true, "n": {n}}}', "sample": lambda r, n: f'"{n}"'})
    j = JournaledBackend(inner, None)
    ask = VLMRequest(role="judge", system="s", text="did it work?")
    assert j.complete(ask).text == j.complete(VLMRequest(role="judge", system="s", text="did it work?")).text
    assert inner.counts == {"judge": 1} and j.stats.deduplicated == 1 and j.stats.calls == 1
    texts = [j.complete(VLMRequest(role="sample", system="s", text="propose", repeat=i)).text for i in (0, 1)]
    assert texts == ['"0"', '"1"'] and inner.counts["sample"] == 2


class _Counting:
    """The offline stand-in, counting requests by role (and physics questions by object)."""

    name, model = "offline", "offline-heuristic-v1"

    def __init__(self):
        from simpact.offline.backend import OfflineBackend

        self.inner = OfflineBackend()
        self.requests: list[VLMRequest] = []
        self._lock = threading.Lock()

    def complete(self, request):
        with self._lock:
            self.requests.append(request)
        return self.inner.complete(request)

    def roles(self, role: str) -> list[VLMRequest]:
        return [q for q in self.requests if q.role == role]


def test_a_plural_reference_asks_one_q2_and_judging_the_real_outcome_is_one_call(tmp_path):
    """non_toppling_push ("align with the others", three other cartons): Q1 once, one Q2 for the white carton and
    one for the group, over the whole demo; after execution only the judge is asked."""
    from simpact.lab.registry import make_world
    from simpact.planning.replan import ReplanConfig, plan_and_execute

    be = _Counting()
    world = make_world("non_toppling_push", seed=3)
    try:
        r = plan_and_execute(
            world, be, ReplanConfig(max_attempts=1, planner=PlannerConfig(k=2, k_max=2, **FAST)), run_dir=tmp_path
        )
    finally:
        world.close()
    q2 = [q.context["object_name"] for q in be.roles("physics")]
    assert len(be.roles("objects")) == 1 and len(q2) == len(set(q2)) == 2, q2
    scene = json.loads((tmp_path / "attempt_1" / "scene" / "scene.json").read_text())
    assert sum(o["name"].startswith("other_carton") for o in scene["objects"]) == 3
    assert r.attempts[0].executed
    feedback = json.loads((tmp_path / "attempt_1" / "attempt.json").read_text())["feedback_vlm"]
    assert feedback["calls"] == 1 and feedback["by_stage"]["judging"]["calls"] == 1


def test_perception_memory_answers_a_known_question_whatever_the_image_and_asks_a_new_one():
    """Q1 for the same instruction and Q2 for the same object are answered from memory for a new image; Q2 for
    an object not asked about before reaches the backend."""
    import numpy as np

    from simpact.perception.physics import RigidAnswer

    inner = RoleBackend({"physics": lambda r, n: json.dumps({"mass_kg": 0.2 + n, "friction": 0.5})})
    mem = PerceptionMemory()
    be = mem.wrap(inner)

    def q2(obj, shade):
        return VLMRequest(
            role="physics",
            system="s",
            text=f"Q2 {obj}",
            images=(np.full((4, 4, 3), shade, np.uint8),),
            schema=RigidAnswer,
            context={"question": "Q2", "object_name": obj, "object_kind": "rigid"},
        )

    first = be.complete(q2("white carton", 0))
    again = be.complete(q2("white carton", 255))
    other = be.complete(q2("blue box", 255))
    assert first.text == again.text and again.parsed.mass_kg == pytest.approx(0.2)
    assert json.loads(other.text)["mass_kg"] == pytest.approx(1.2) and inner.counts == {"physics": 2}
    assert mem.hits == 1


class _Priced(RoleBackend):
    """A fake with a price-table name whose usage equals the simpact estimate, so the budget's guess is exact."""

    name = "openai"

    def complete(self, request):
        reply = super().complete(request)
        return VLMReply(
            text=reply.text, model=reply.model, input_tokens=estimate_input_tokens(request), output_tokens=0
        )


def test_max_calls_stops_the_run_cleanly_and_a_higher_limit_resumes_it(scene, observation, tmp_path):
    """max_calls=3 (K=4: two sampling calls, an optimizer call, then a judge): the run stops before call 4 with
    its plan so far and run.json 'stopped'; rerun without the limit, only the judge is asked."""
    first = _backend()
    r = plan(
        observation, vlm=first, config=PlannerConfig(k=4, k_max=7, max_calls=3, **FAST), scene=scene, run_dir=tmp_path
    )
    assert r.stopped and "--max-calls 3" in r.stopped and len(first.requests) == 3
    assert r.chosen_index is not None and r.vlm["calls"] == 3
    meta = json.loads((tmp_path / "run.json").read_text())
    assert meta["status"] == "stopped" and meta["vlm"]["calls"] == 3
    second = _backend()
    r2 = plan(observation, vlm=second, config=PlannerConfig(k=4, k_max=7, **FAST), scene=scene, run_dir=tmp_path)
    assert [q.role for q in second.requests] == ["judge"] and r2.stopped is None and r2.success
    assert json.loads((tmp_path / "run.json").read_text())["status"] == "done"


def test_max_cost_stops_before_a_call_that_would_exceed_it(scene, observation, tmp_path, monkeypatch):
    """At $1 per million input tokens and a limit of 2.5 sampling calls' cost, two calls are made and the run
    stops before the third, never above the limit."""
    prices = tmp_path / "prices.json"
    prices.write_text(json.dumps({"models": {"openai:fake-priced": {"input": 1.0, "output": 0.0}}}))
    monkeypatch.setenv("SIMPACT_PRICES", str(prices))
    be = _Priced(_backend().handlers, model="fake-priced")
    probe = plan(
        observation,
        vlm=_Priced(_backend().handlers, model="fake-priced"),
        config=PlannerConfig(k=2, k_max=2, **FAST),
        scene=scene,
    )
    one_call = probe.vlm["cost_usd"]
    cfg = PlannerConfig(k=6, k_max=6, max_cost_usd=2.5 * one_call, concurrency=1, **FAST)
    r = plan(observation, vlm=be, config=cfg, scene=scene, run_dir=tmp_path / "run")
    assert len(be.requests) == 2 and r.stopped and "--max-cost-usd" in r.stopped
    assert r.vlm["cost_usd"] == pytest.approx(2 * one_call) and r.vlm["cost_usd"] <= cfg.max_cost_usd


def test_a_cost_limit_on_an_unpriced_model_is_refused_before_any_call(scene, observation):
    """--max-cost-usd with a model the price table does not know: a ConfigError naming SIMPACT_PRICES."""
    be = _backend()
    with pytest.raises(ConfigError, match="SIMPACT_PRICES"):
        plan(observation, vlm=be, config=PlannerConfig(k=2, k_max=2, max_cost_usd=1.0, **FAST), scene=scene)
    assert be.requests == []


def test_calls_tokens_and_cost_per_stage_reach_the_json_output_run_json_and_the_report(observation, tmp_path):
    """`simpact plan --json` and run.json carry vlm.by_stage (sampling: 1 call of 100 + 20 tokens with the test
    fake), and the report shows the per-stage table."""
    from simpact.planning.report import render_report

    from .helpers import CARTON
    from .test_loop_cli_report import _one_json

    obs_dir = observation.save(tmp_path / "obs")
    run = tmp_path / "run"
    res = CliRunner().invoke(
        main,
        [
            "plan",
            str(obs_dir),
            "--out",
            str(run),
            "--scene",
            str(CARTON),
            "--vlm",
            "planner_test_fake",
            "--k",
            "2",
            "--k-max",
            "3",
            "--workers",
            "0",
            "--json",
        ],
    )
    assert res.exit_code == 0, res.output
    vlm = _one_json(res.output)["vlm"]
    assert vlm["by_stage"]["sampling"] == {"calls": 1, "input_tokens": 100, "output_tokens": 20, "cost_usd": 0.0}
    assert vlm["calls"] == sum(d["calls"] for d in vlm["by_stage"].values()) and vlm["unpriced_calls"] == vlm["calls"]
    assert json.loads((run / "run.json").read_text())["vlm"] == vlm
    page = render_report(run)
    assert "cost (USD)" in page and "sampling" in page
