"""The run directory: written as the run goes, free of API keys, resumable without repeating finished work."""

from __future__ import annotations

import json
import os

import pytest

from simpact.planning import PlannerConfig, plan
from simpact.planning.rundir import is_planned, planned_rollouts, read_frame, read_scene, recorded_world_success

from .helpers import RoleBackend, judge_from_state, opt_push, push

SECRET = "sk-test-THIS-MUST-NEVER-BE-WRITTEN-0123456789"


class Killed(BaseException):
    """Stands for a kill: not an Exception, so nothing in the planner catches it."""


def _backend(**kw) -> RoleBackend:
    # Answers depend on the request only (not on the backend's call count), as a deterministic model's would.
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
            "optimize": lambda r, n: json.dumps(
                {"action_proposals": [opt_push(0.22, 0.01 * len(r.context["rollouts"]))]}
            ),
            "judge": judge_from_state(),
        },
        **kw,
    )


CFG = PlannerConfig(k=4, k_max=7, workers=0, record={"width": 160, "height": 120})


def test_the_run_directory_holds_every_call_rollout_and_the_final_plan(scene, observation, tmp_path):
    """observation/, scene/, calls/NNNN_role/{request,reply}.json with images, rollouts/NNNN/, plan.json and
    result.json."""
    r = plan(observation, vlm=_backend(), config=CFG, scene=scene, run_dir=tmp_path)
    assert (tmp_path / "observation" / "rgb.png").is_file() and (tmp_path / "scene" / "scene.json").is_file()
    calls = sorted(p.name for p in (tmp_path / "calls").iterdir())
    assert calls[:2] == ["0000_sample", "0001_sample"] and calls[2] == "0002_optimize" and len(calls) == r.vlm_calls
    req = json.loads((tmp_path / "calls" / "0000_sample" / "request.json").read_text())
    assert req["schema"] == "SampleProposalSetWire" and req["images"] == ["fig_0.png"] and req["system"]
    assert (tmp_path / "calls" / "0000_sample" / "fig_0.png").is_file()
    rep = json.loads((tmp_path / "calls" / "0000_sample" / "reply.json").read_text())
    assert rep["input_tokens"] == 100 and rep["parsed"]["action_proposals"][0]["description"] == "high 0"
    assert len(list((tmp_path / "rollouts").iterdir())) == r.rollouts
    assert (tmp_path / "rollouts" / "0000" / "rollout.json").is_file()
    res = json.loads((tmp_path / "result.json").read_text())
    assert res["chosen_index"] == r.chosen_index and len(res["history"]) == len(r.history)
    assert json.loads((tmp_path / "plan.json").read_text())["waypoints"] == [w.to_context() for w in r.waypoints]


def test_a_finished_run_reads_back_each_distinct_plan_once_and_the_chosen_one(scene, observation, tmp_path):
    """A run is planned once result.json exists; its plans read back one per rollout key, every proposal counted,
    the chosen one executing the run's waypoints, with the scene and frame the run saved."""
    assert not is_planned(tmp_path)
    r = plan(observation, vlm=_backend(), config=CFG, scene=scene, run_dir=tmp_path)
    assert is_planned(tmp_path)
    plans = planned_rollouts(tmp_path)
    keys = {(tmp_path / p.rollout_dir / "key.txt").read_text() for p in plans}
    assert len(keys) == len(plans) and sum(p.proposals for p in plans) == len(r.history)
    (chosen,) = [p for p in plans if p.chosen]
    assert list(read_frame(tmp_path).waypoints_to_world(chosen.rollout.waypoints)) == list(r.waypoints)
    assert read_scene(tmp_path).object_names == scene.object_names
    assert recorded_world_success(tmp_path) is None  # planned, never executed: no world verdict


def test_api_keys_never_appear_in_any_run_directory_file(scene, observation, tmp_path, monkeypatch):
    """A backend that sees OPENAI_API_KEY and echoes it in replies and errors leaves no trace of it on disk."""
    monkeypatch.setenv("OPENAI_API_KEY", SECRET)
    be = _backend()
    leak = be.handlers["sample"]
    be.handlers["sample"] = lambda r, n: (
        (f"key {os.environ['OPENAI_API_KEY']} " + leak(r, n))
        if n == 0
        else (_ for _ in ()).throw(RuntimeError(f"auth failed for {os.environ['OPENAI_API_KEY']}"))
    )
    plan(observation, vlm=be, config=CFG, scene=scene, run_dir=tmp_path)
    files = [p for p in tmp_path.rglob("*") if p.is_file()]
    assert len(files) > 10
    for p in files:
        assert SECRET.encode() not in p.read_bytes(), p
    assert any("auth failed" in p.read_text() for p in tmp_path.rglob("error.json"))


@pytest.mark.parametrize("kill_at", [2, 4, 6])
def test_a_killed_run_resumes_without_repeating_a_finished_call_or_rollout(scene, observation, tmp_path, kill_at):
    """Kill at call kill_at, resume in the same directory: the new backend is asked only the unfinished calls
    and no finished rollout is simulated again; the result equals an uninterrupted run."""
    first = _backend(fail_after=kill_at, exc=Killed())
    with pytest.raises(Killed):
        plan(observation, vlm=first, config=CFG, scene=scene, run_dir=tmp_path)
    done_calls = len(first.requests)
    done_rollouts = (
        sum(1 for d in (tmp_path / "rollouts").glob("*") if (d / "key.txt").is_file())
        if (tmp_path / "rollouts").is_dir()
        else 0
    )
    second = _backend()
    r = plan(observation, vlm=second, config=CFG, scene=scene, run_dir=tmp_path)
    fresh = _backend()
    ref = plan(observation, vlm=fresh, config=CFG, scene=scene)
    assert len(second.requests) == len(fresh.requests) - done_calls
    assert r.resumed_calls == done_calls and r.resumed_rollouts == done_rollouts
    assert r.rollouts == ref.rollouts and r.chosen_index == ref.chosen_index and r.success == ref.success
    finished_texts = [q.text for q in first.requests]
    assert not any(q.text in finished_texts and q.role == "optimize" for q in second.requests)


def test_a_resumed_run_shows_the_vlm_the_same_screenshots_though_its_pickles_hold_none(scene, observation, tmp_path):
    """rollout.pkl leaves the screenshots to the PNGs beside it; a run killed before its optimizer call resumes
    with the optimizer shown exactly the pixels an uninterrupted run shows."""
    import pickle

    import numpy as np

    with pytest.raises(Killed):
        plan(observation, vlm=_backend(fail_after=3, exc=Killed()), config=CFG, scene=scene, run_dir=tmp_path)
    pickles = list((tmp_path / "rollouts").glob("*/rollout.pkl"))
    assert pickles
    for p in pickles:
        r = pickle.loads(p.read_bytes())
        assert r.initial.screenshot is None and all(s.screenshot is None for s in r.snapshots)
        assert list(p.parent.glob("rollout_screenshot_*.png"))
    second, fresh = _backend(), _backend()
    plan(observation, vlm=second, config=CFG, scene=scene, run_dir=tmp_path)
    plan(observation, vlm=fresh, config=CFG, scene=scene)
    resumed = next(q for q in second.requests if q.role == "optimize")
    ref = next(q for q in fresh.requests if q.role == "optimize" and q.text == resumed.text)
    assert len(resumed.images) == len(ref.images) > 2
    assert all(np.array_equal(a, b) for a, b in zip(resumed.images, ref.images, strict=True))


def test_repeated_identical_sampling_calls_stay_distinct_in_the_journal(scene, observation, tmp_path):
    """Sampling calls with the same text are keyed by occurrence: a resumed run replays each one's own reply."""
    plan(observation, vlm=_backend(), config=CFG, scene=scene, run_dir=tmp_path)
    keys = [json.loads((d / "reply.json").read_text())["key"] for d in sorted((tmp_path / "calls").glob("*_sample"))]
    assert keys[0].split("#")[0] == keys[1].split("#")[0] and keys[0] != keys[1]
    again = _backend()
    r = plan(observation, vlm=again, config=CFG, scene=scene, run_dir=tmp_path)
    assert again.requests == [] and r.history[2].proposal.description == "high 1"


def test_a_perceived_run_resumes_with_the_same_context_and_repeats_no_call(tmp_path):
    """On a lab observation the scene and its object roles are perceived once; a killed run resumes from the
    saved scene and labels, so the resumed prompts match and only unfinished calls reach the backend."""
    from simpact.lab import make

    with make("non_toppling_push", seed=7) as world:
        obs = world.observe()
    first = _backend(fail_after=4, exc=Killed(), fail_roles=("sample", "optimize", "judge"))
    with pytest.raises(Killed):
        plan(obs, vlm=first, config=CFG, run_dir=tmp_path)
    roles = json.loads((tmp_path / "scene" / "labels.json").read_text())["roles"]
    assert roles["white_carton"] == "target" and set(roles.values()) <= {"target", "reference", "support", "obstacle"}
    second = _backend()
    plan(obs, vlm=second, config=CFG, run_dir=tmp_path)
    fresh = _backend()
    plan(obs, vlm=fresh, config=CFG, run_dir=tmp_path / "fresh")
    planning = ("sample", "optimize", "judge")
    count = lambda be: sum(1 for q in be.requests if q.role in planning)  # noqa: E731
    assert count(second) == count(fresh) - count(first)
    assert not any(q.role in ("objects", "physics") for q in second.requests)
    assert len(list(tmp_path.glob("calls/*/reply.json"))) == count(fresh)  # each planning call answered once
