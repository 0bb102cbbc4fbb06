"""Algorithm 1's control flow with fake backends: K, K_max, first-success stop, the optimizer's context,
robustness to hostile replies, and the variants."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from simpact.errors import RegistryError
from simpact.planning import PlannerConfig, PlanResult, plan, variants

from .helpers import RoleBackend, judge_from_state, opt_push, push, sampler

FAST = dict(workers=0, record={"width": 160, "height": 120})


def _sampling_backend(opt_dx=(0.15,), judge=None, **kw) -> RoleBackend:
    """Sampler alternates a high (toppling) and a low push; the optimizer's n-th answer pushes low by opt_dx[n]."""
    return RoleBackend(
        {
            "sample": sampler(lambda n, k: [push(0.12, 0.12, f"high {n}"), push(0.21, 0.12, f"low {n}")][:k]),
            "optimize": lambda r, n: json.dumps(
                {"action_proposals": [opt_push(0.22, opt_dx[min(n, len(opt_dx) - 1)])]}
            ),
            "judge": judge or judge_from_state(),
            "select": lambda r, n: json.dumps({"reasoning": "first", "best_index": 0}),
            # by the request, not the call count: the verify calls (and the sampling calls, which number the
            # descriptions) run concurrently and arrive in any order
            "verify": lambda r, n: json.dumps(
                {
                    "reasoning": "looks fine",
                    "success": '"low ' in json.dumps(r.context["proposal"]),
                    "score": 0.5 if '"low ' in json.dumps(r.context["proposal"]) else 0.1,
                }
            ),
        },
        **kw,
    )


def test_the_planner_stops_at_the_first_judged_success(scene, observation):
    """The first optimized proposal succeeds: one optimizer call, one judge call, K + 1 steps, that one chosen."""
    be = _sampling_backend()
    r = plan(observation, vlm=be, config=PlannerConfig(k=4, k_max=7, **FAST), scene=scene)
    assert isinstance(r, PlanResult) and r.success
    assert be.counts == {"sample": 2, "optimize": 1, "judge": 1}
    assert len(r.history) == 5 and r.chosen_index == 4 and r.history[4].stage == "optimize"
    assert r.rollout is r.history[4].rollout and r.waypoints_table == r.history[4].waypoints
    # The world frame is the table frame up to the measured plane (a rendered, noise-free depth: micrometres).
    np.testing.assert_allclose(
        [w.pose.position for w in r.waypoints], [w.pose.position for w in r.waypoints_table], atol=1e-4
    )
    assert r.vlm_calls == 4 and r.rollouts == 5


def test_without_success_the_planner_uses_k_max_and_returns_the_best_judged(scene, observation):
    """Nothing succeeds: ceil(K/2) sampling calls, K_max - K optimizer calls, K_max steps; best score chosen."""
    scores = iter([0.2, 0.9, 0.4])
    be = _sampling_backend(judge=lambda r, n: json.dumps({"reasoning": "no", "success": False, "score": next(scores)}))
    cfg = PlannerConfig(k=5, k_max=8, **FAST)
    r = plan(observation, vlm=be, config=cfg, scene=scene)
    assert not r.success and be.counts == {"sample": math.ceil(5 / 2), "optimize": 3, "judge": 3}
    assert len(r.history) == 8 and [s.stage for s in r.history].count("sample") == 5
    assert r.chosen_index == 6 and r.verdict.score == 0.9


def test_every_rollout_so_far_is_in_the_optimizers_context_with_its_screenshots(scene, observation):
    """Optimizer call n sees K + n entries; every snapshot screenshot is attached and named fig_i in order."""
    be = _sampling_backend(judge=lambda r, n: json.dumps({"reasoning": "no", "success": False, "score": 0.1}))
    plan(observation, vlm=be, config=PlannerConfig(k=4, k_max=7, **FAST), scene=scene)
    opt = [q for q in be.requests if q.role == "optimize"]
    assert [len(q.context["rollouts"]) for q in opt] == [4, 5, 6]
    for q in opt:
        named = [s["screenshot"] for e in q.context["rollouts"] for s in e["context"]["snapshots"]]
        assert named == [f"fig_{i}.png" for i in range(len(q.images))] == list(q.image_names)
        assert all(max(im.shape[:2]) <= 512 for im in q.images)
        assert '"white_carton"' in q.text and "Rollout 3:" in q.text  # the JSON context is embedded
    last = opt[-1].context["rollouts"]
    assert last[-1]["verdict"] == {"success": False, "reasoning": "no", "score": 0.1, "source": "judge"}
    # The sampling calls run concurrently: they are recorded in the order they start, not by call index.
    samples = sorted((q for q in be.requests if q.role == "sample"), key=lambda q: q.context["call_index"])
    assert [q.context["call_index"] for q in samples] == [0, 1] and samples[0].image_names == ("fig_0.png",)
    assert "fig_0.png" in samples[0].text and '"workspace"' in samples[0].text


@pytest.mark.parametrize(
    "bad",
    [
        "this is not JSON at all",
        json.dumps({"action_proposals": [{"description": "x", "action_sequence": [{"type": "TELEPORT", "to": 1}]}]}),
        json.dumps({"action_proposals": [push(0.0, 5.0, "far outside the workspace")]}),
        json.dumps(
            {"action_proposals": [{"description": "nan", "action_sequence": [{"type": "PUSH", "delta_x": "NaN"}]}]}
        ),
        json.dumps([1, 2, {"type": None}]),
    ],
)
def test_a_hostile_reply_is_repaired_or_recorded_and_never_crashes_the_planner(scene, observation, bad):
    """Every sampling answer is bad: the planner asks for repairs, records errors and still returns a result."""
    be = _sampling_backend()
    be.handlers["sample"] = lambda r, n: bad
    r = plan(observation, vlm=be, config=PlannerConfig(k=2, k_max=3, max_repairs=1, **FAST), scene=scene)
    assert isinstance(r, PlanResult)
    assert r.history[0].error and r.history[0].rollout is None
    assert be.counts["sample"] == 2  # one answer and one repair
    assert "previous answer was invalid" in be.requests[1].text
    assert r.history[-1].stage == "optimize" and r.success  # the optimizer still found the plan


_json = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
    lambda c: (
        st.lists(c, max_size=4)
        | st.dictionaries(
            st.sampled_from(
                [
                    "action_proposals",
                    "action_sequence",
                    "type",
                    "delta_x",
                    "delta_z",
                    "width",
                    "success",
                    "score",
                    "best_index",
                    "description",
                    "PUSH",
                    "move",
                ]
            ),
            c,
            max_size=4,
        )
    ),
    max_leaves=20,
)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(replies=st.lists(_json, min_size=1, max_size=6))
def test_arbitrary_json_replies_always_give_a_plan_result(scene, observation, replies):
    """Whatever JSON the model returns for every role, plan() returns a PlanResult."""
    texts = [json.dumps(v) for v in replies]
    be = RoleBackend(
        {role: (lambda r, n: texts[n % len(texts)]) for role in ("sample", "optimize", "judge", "select", "verify")}
    )
    r = plan(
        observation,
        vlm=be,
        config=PlannerConfig(k=2, k_max=3, max_repairs=0, workers=0, record={"screenshots": False}),
        scene=scene,
    )
    assert isinstance(r, PlanResult) and len(r.history) <= 3


def test_no_sim_proposes_and_verifies_without_rollouts(scene, observation):
    """no_sim: K proposals, one verify call each, no rollout, the predicted success chosen."""
    be = _sampling_backend()
    r = plan(observation, vlm=be, config=PlannerConfig(variant="no_sim", k=3, k_max=5, **FAST), scene=scene)
    assert be.counts == {"sample": 2, "verify": 3} and r.rollouts == 0 and r.rollout is None
    assert r.chosen_index == 1 and r.success and r.verdict.source == "verify"


def test_no_optimizer_selects_the_best_initial_rollout_and_judges_it(scene, observation):
    """no_optimizer: one select call over the K rollouts, then the judge; no optimizer call."""
    be = _sampling_backend()
    be.handlers["select"] = lambda r, n: json.dumps({"reasoning": "the low push", "best_index": 1})
    r = plan(observation, vlm=be, config=PlannerConfig(variant="no_optimizer", k=4, k_max=7, **FAST), scene=scene)
    assert be.counts == {"sample": 2, "select": 1, "judge": 1}
    assert len(be.requests[2].context["rollouts"]) == 4 and r.chosen_index == 1
    assert (
        r.verdict is not None
        and r.verdict.source == "judge"
        and be.requests[3].context["outcome"]["rollout_index"] == 1
    )


def test_no_sampler_draws_five_times_k_gaussian_samples_then_optimizes(scene, observation):
    """no_sampler: 5K Gaussian move sequences inside the workspace, no sampling call, then the VLM optimizer."""
    be = _sampling_backend()
    r = plan(observation, vlm=be, config=PlannerConfig(variant="no_sampler", k=2, k_max=3, **FAST), scene=scene)
    gauss = [s for s in r.history if s.stage == "gaussian"]
    assert len(gauss) == 10 and all(s.rollout is not None and s.error is None for s in gauss)
    assert "sample" not in be.counts and be.counts["optimize"] == 1
    assert len(be.requests[0].context["rollouts"]) == 10


def test_cem_simulates_every_sample_and_the_vlm_only_picks_group_winners(scene, observation):
    """cem: per iteration `samples` rollouts, shown/group_size select calls; then a final select and a judge."""
    be = _sampling_backend()
    cfg = PlannerConfig(variant="cem", cem={"samples": 8, "shown": 6, "group_size": 3, "iterations": 2}, **FAST)
    r = plan(observation, vlm=be, config=cfg, scene=scene)
    assert r.rollouts == 16 and len(r.history) == 16
    assert be.counts == {"select": 2 * 2 + 1, "judge": 1}
    assert all(len(q.context["rollouts"]) in (3, 2) for q in be.requests if q.role == "select")
    assert r.chosen_index is not None and r.history[r.chosen_index].iteration == 2


def test_the_variant_registry_rejects_duplicates_and_lists_valid_names():
    """register raises on a taken name; an unknown name's error lists every variant."""
    assert variants.names() == ["cem", "no_optimizer", "no_sampler", "no_sim", "simpact"]
    with pytest.raises(RegistryError):
        variants.register(variants.get("simpact"))
    with pytest.raises(RegistryError, match="no_sampler"):
        variants.get("nope")


def test_parallel_rollouts_equal_in_process_rollouts(scene, observation):
    """Two worker processes (forkserver) give the same final object poses as the in-process runner."""
    import numpy as np

    a = plan(observation, vlm=_sampling_backend(), config=PlannerConfig(k=4, k_max=5, workers=0), scene=scene)
    b = plan(observation, vlm=_sampling_backend(), config=PlannerConfig(k=4, k_max=5, workers=2), scene=scene)
    for sa, sb in zip(a.history, b.history, strict=True):
        np.testing.assert_allclose(
            sa.rollout.final.objects["white_carton"].position_m,
            sb.rollout.final.objects["white_carton"].position_m,
            atol=1e-9,
        )


def test_a_half_valid_answer_keeps_its_valid_proposal_and_records_the_other(scene, observation):
    """With repairs exhausted, an answer whose second proposal leaves the workspace is salvaged: the first is
    simulated, the second kept as an error step naming the workspace limit."""
    be = _sampling_backend()
    be.handlers["sample"] = lambda r, n: json.dumps(
        {"action_proposals": [push(0.21, 0.12, "fine"), push(0.0, 5.0, "too far")]}
    )
    r = plan(observation, vlm=be, config=PlannerConfig(k=2, k_max=2, max_repairs=0, **FAST), scene=scene)
    assert [s.proposal.description for s in r.history] == ["fine", "too far"]
    assert r.history[0].rollout is not None and r.history[0].error is None
    assert r.history[1].rollout is None and "workspace maximum" in r.history[1].error
