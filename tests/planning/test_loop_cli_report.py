"""Replanning, the demo/plan/report commands and the HTML report."""

from __future__ import annotations

import json
import re
from dataclasses import dataclass

import pytest
from click.testing import CliRunner

from simpact.cli.main import main
from simpact.errors import RegistryError
from simpact.planning import PlannerConfig, plan
from simpact.planning import replan as replan_mod
from simpact.planning.replan import ReplanConfig, plan_and_execute
from simpact.planning.report import render_report
from simpact.vlm import registry

from .helpers import CARTON, RoleBackend, judge_from_state, opt_push, push, sampler


def _handlers(real_done_at: int | None):
    """Sampling/optimizer answers from the scene context; the judge of a real outcome says done at call
    ``real_done_at`` (1-based), simulated outcomes are judged by measurement."""
    real = {"n": 0}
    sim_judge = judge_from_state()

    def judge(r, n):
        if r.context["outcome"]["source"] == "real":
            real["n"] += 1
            done = real_done_at is not None and real["n"] >= real_done_at
            return json.dumps({"reasoning": f"real outcome {real['n']}", "success": done, "score": 0.5})
        return sim_judge(r, n)

    def sample(r, n):
        g = r.context["scene"]["gripper"]["position"]
        drop = max(0.0, g[2] - 0.03)
        return json.dumps(
            {
                "action_proposals": [push(drop, 0.1, "low push"), push(drop - 0.1, 0.1, "high push")][
                    : r.context["n_proposals"]
                ]
            }
        )

    def optimize(r, n):
        g = r.context["scene"]["gripper"]["position"]
        return json.dumps({"action_proposals": [opt_push(max(0.0, g[2] - 0.03), 0.12)]})

    return {"sample": sample, "optimize": optimize, "judge": judge}


_STATE = {"done_at": 2}


def _factory(model: str = "fake-1", **_):
    return RoleBackend(_handlers(_STATE["done_at"]), model=model)


try:
    registry.register("planner_test_fake", _factory)
except RegistryError:
    pass


def _one_json(output: str) -> dict:
    lines = [ln for ln in output.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, output
    return json.loads(lines[0])


def test_demo_runs_the_full_loop_on_a_lab_world_and_replans_until_the_judge_is_satisfied(tmp_path):
    """`simpact demo` observes, perceives, plans, executes, re-perceives, judges, and replans once."""
    _STATE["done_at"] = 2
    out = tmp_path / "demo"
    res = CliRunner().invoke(
        main,
        [
            "demo",
            "non_toppling_push",
            "--seed",
            "3",
            "--out",
            str(out),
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
    d = _one_json(res.output)
    assert {"success", "attempts", "vlm_calls", "rollouts", "seconds"} <= set(d)
    assert d["attempts"] == 2 and d["judge_success"] is True and isinstance(d["success"], bool)
    assert {"perception", "sampling", "rollouts", "optimization", "judging", "execution", "total"} <= set(d["seconds"])
    assert (out / "attempt_1" / "after" / "rgb.png").is_file() and (out / "attempt_2" / "result.json").is_file()
    assert (out / "demo.json").is_file()
    page = render_report(out)
    assert "attempt 2" in page and "real outcome 1" in page


@dataclass
class _Exec:
    observation: object
    verdict: object = None
    failure: str | None = None


class _FakeWorld:
    def __init__(self, obs, failure=None):
        self.obs, self.executed, self.failure = obs, 0, failure

    def observe(self):
        return self.obs

    def execute(self, waypoints):
        self.executed += 1
        return _Exec(self.obs, failure=self.failure)


@dataclass
class _Perceived:
    scene: object

    def summary(self):
        return {}


@pytest.fixture
def perceived_as_scene(scene, monkeypatch):
    """Perception (first and after each execution) returns the given scene."""
    monkeypatch.setattr(replan_mod, "perceive_scene", lambda obs, vlm, known=None: _Perceived(scene))
    monkeypatch.setattr("simpact.planning.planner.perceive_scene", lambda obs, vlm, known=None: _Perceived(scene))


def test_replanning_stops_after_three_attempts_when_the_judge_never_says_done(
    perceived_as_scene, scene, observation, monkeypatch
):
    """The judge keeps saying 'not done': three plans, three executions, each later plan from the new scene."""

    world = _FakeWorld(observation)
    be = RoleBackend(_handlers(None))
    cfg = ReplanConfig(planner=PlannerConfig(k=2, k_max=3, workers=0, record={"width": 160, "height": 120}))
    r = plan_and_execute(world, be, cfg)
    assert len(r.attempts) == 3 and world.executed == 3 and not r.done
    assert all(a.judge is not None and not a.judge.success for a in r.attempts)


def test_an_executor_fault_ends_the_loop_without_judging_or_replanning(
    perceived_as_scene, scene, observation, monkeypatch, tmp_path
):
    """A faulted execution (the lab's ground truth diverged, a robot error) is reported, not replanned from."""

    world = _FakeWorld(observation, failure="the ground-truth simulation diverged")
    cfg = ReplanConfig(planner=PlannerConfig(k=2, k_max=3, workers=0, record={"width": 160, "height": 120}))
    r = plan_and_execute(world, RoleBackend(_handlers(None)), cfg, run_dir=tmp_path)
    assert len(r.attempts) == 1 and world.executed == 1 and r.attempts[0].judge is None
    assert r.attempts[0].note == "execution failed: the ground-truth simulation diverged"
    assert "execution failed" in (tmp_path / "attempt_1" / "attempt.json").read_text()


def test_a_replan_that_cannot_be_planned_keeps_the_executed_attempt_and_its_verdict(
    perceived_as_scene, scene, observation, monkeypatch
):
    """Attempt 2's planning raises (an object no longer seen): the loop ends, attempt 1's world verdict stands."""
    from simpact.errors import PerceptionError
    from simpact.lab.verdict import Verdict
    from simpact.planning.replan import demo_summary

    real_plan, calls = replan_mod.plan, []

    def plan_once(*a, **kw):
        calls.append(1)
        if len(calls) > 1:
            raise PerceptionError("no segment found for 'blue bowl'")
        return real_plan(*a, **kw)

    monkeypatch.setattr(replan_mod, "plan", plan_once)

    class _World(_FakeWorld):
        def execute(self, waypoints):
            self.executed += 1
            return _Exec(self.obs, verdict=Verdict(True, "stacked", {}))

    world = _World(observation)
    cfg = ReplanConfig(planner=PlannerConfig(k=2, k_max=3, workers=0, record={"width": 160, "height": 120}))
    r = plan_and_execute(world, RoleBackend(_handlers(None)), cfg)
    assert [a.executed for a in r.attempts] == [True, False] and world.executed == 1
    assert r.attempts[1].note.startswith("replanning failed: no segment found")
    d = demo_summary(r)
    assert d["success"] is True and d["verdict"]["reason"] == "stacked"


def test_plan_command_prints_one_json_object_and_writes_the_run_dir(observation, tmp_path):
    """`simpact plan OBS --out RUN --json` with a given scene prints exactly one JSON object."""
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
            "4",
            "--workers",
            "0",
            "--json",
        ],
    )
    assert res.exit_code == 0, res.output
    d = _one_json(res.output)
    assert d["variant"] == "simpact" and d["proposals"] <= 4 and (run / "result.json").is_file()
    bad = CliRunner().invoke(main, ["plan", str(obs_dir), "--out", str(run), "--planner", "nope", "--json"])
    assert bad.exit_code == 2 and "no_sampler" in _one_json(bad.output)["message"]


def test_the_report_is_self_contained_and_shows_proposals_rollouts_and_verdicts(scene, observation, tmp_path):
    """Every image is a data URL wherever the page is written (relative links only with --link-images), nothing
    is fetched from the network, and the page carries the proposals' descriptions, the actions, each rollout's
    snapshots and the judge's reasoning."""
    be = RoleBackend(
        {
            "sample": sampler(lambda n, k: [push(0.21, 0.12, f"plan number {n}")] * k),
            "optimize": lambda r, n: json.dumps({"action_proposals": [opt_push(0.22, 0.15)]}),
            "judge": judge_from_state(),
        }
    )
    plan(observation, vlm=be, config=PlannerConfig(k=2, k_max=3, workers=0), scene=scene, run_dir=tmp_path / "r")
    res = CliRunner().invoke(main, ["report", str(tmp_path / "r"), "--out", str(tmp_path / "page.html"), "--json"])
    assert res.exit_code == 0, res.output
    assert _one_json(res.output)["report"] == str(tmp_path / "page.html")
    page = (tmp_path / "page.html").read_text()
    srcs = re.findall(r'src="([^"]*)"', page)
    assert srcs and all(s.startswith("data:image/") for s in srcs)
    inside = tmp_path / "r" / "report.html"
    assert CliRunner().invoke(main, ["report", str(tmp_path / "r")]).exit_code == 0
    assert all(s.startswith("data:image/") for s in re.findall(r'src="([^"]*)"', inside.read_text()))
    assert CliRunner().invoke(main, ["report", str(tmp_path / "r"), "--link-images"]).exit_code == 0
    links = re.findall(r'src="([^"]*)"', inside.read_text())
    assert links and all((tmp_path / "r" / s).is_file() for s in links)  # relative links with --link-images
    assert not re.search(r'(href|src)="https?:', page) and "@import" not in page
    assert "plan number 0" in page and "DESCEND" in page and "optimized push" in page
    assert "dx=" in page  # the judge's reasoning
    assert page.count("after action") >= 3 * 4 and "class='anim'" in page
