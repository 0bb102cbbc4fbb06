"""Runs answered by hand through the ``manual`` backend (a person reading each request's prompt and images and
writing the reply a VLM would; never a model's output) replay to the same plan and the same verdict.

Each fixture under tests/fixtures/hand_answered/NAME/ holds the first observation, the recorded transcript
(``RecordingBackend``), ``expected.json`` (the world, seed, planner settings and what the run gave) and a README
saying who answered, how, and what was confusing. A prompt, context or perception change that alters a request
makes its replay fail with the request's role: re-record it (docs/vlm.md, "Hand-answered runs").
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from simpact.core.observation import Observation
from simpact.planning import PlannerConfig, plan
from simpact.vlm.backends.replay import ReplayBackend

ROOT = Path(__file__).resolve().parents[1] / "fixtures" / "hand_answered"


def discover(root: Path) -> list[str]:
    """The fixture names under ``root``; a missing or empty folder is an error, never an empty test list."""
    if not root.is_dir():
        raise FileNotFoundError(f"no hand-answered fixtures at {root}: the replay tests would test nothing")
    names = sorted(p.name for p in root.iterdir() if (p / "expected.json").exists())
    if not names:
        raise FileNotFoundError(f"{root} holds no fixture (a NAME/expected.json): the replay tests would test nothing")
    return names


FIXTURES = discover(ROOT)
# A fixture whose first plan takes minutes (MPM rollouts on a CPU) replays in the slow suite only.
FIRST_PLAN = [
    pytest.param(n, marks=pytest.mark.slow) if json.loads((ROOT / n / "expected.json").read_text()).get("slow") else n
    for n in FIXTURES
]


def _load(name: str) -> tuple[Path, dict]:
    d = ROOT / name
    return d, json.loads((d / "expected.json").read_text())


def _config(exp: dict) -> PlannerConfig:
    return PlannerConfig(k=exp["k"], k_max=exp["k_max"], variant=exp.get("variant", "simpact"))


def rerecord_command(name: str, exp: dict) -> str:
    """The command that re-records fixture ``name`` by hand (docs/vlm.md, "Hand-answered runs")."""
    return (
        f"simpact demo --world {exp['world']} --seed {exp['seed']} --vlm manual --vlm-option directory=DIR "
        f"--record tests/fixtures/hand_answered/{name}/transcript.jsonl --k {exp['k']} --k-max {exp['k_max']} "
        f"--attempts {exp['attempts_max']} --out RUN, answering every changed request by hand"
    )


def _replay(name: str, d: Path, exp: dict) -> ReplayBackend:
    return ReplayBackend(d / "transcript.jsonl", rerecord=rerecord_command(name, exp))


def test_a_missing_or_empty_fixture_folder_is_an_error_not_an_empty_list(tmp_path):
    """Without fixtures the replay tests would pass over nothing: discovery refuses instead."""
    with pytest.raises(FileNotFoundError, match="would test nothing"):
        discover(tmp_path / "missing")
    with pytest.raises(FileNotFoundError, match="holds no fixture"):
        discover(tmp_path)


def test_every_fixture_docs_vlm_lists_is_present():
    """docs/vlm.md's table of hand-answered runs and the fixtures folder name the same runs."""
    table = (ROOT.parents[2] / "docs" / "vlm.md").read_text(encoding="utf-8")
    listed = set(re.findall(r"^\| (\w+) \| ", table.split("## Hand-answered runs", 1)[1].split("\n## ", 1)[0], re.M))
    assert listed - {"fixture"} == set(FIXTURES)


@pytest.mark.parametrize("name", FIRST_PLAN)
def test_the_first_plan_replays_to_the_recorded_waypoints(name, tmp_path):
    d, exp = _load(name)
    result = plan(Observation.load(d / "observation"), _replay(name, d, exp), _config(exp), run_dir=tmp_path / "run")
    want = exp["first_plan"]
    assert result.success == want["success"]
    assert result.chosen_index == want["chosen_index"]
    got = np.array([[*w.pose.position, *w.pose.quat_wxyz, w.gripper_width_m] for w in result.waypoints])
    np.testing.assert_allclose(got, np.asarray(want["waypoints"]), atol=1e-4)  # result.json keeps 0.1 mm


@pytest.mark.slow
@pytest.mark.parametrize("name", FIXTURES)
def test_the_whole_loop_replays_to_the_recorded_verdict(name, tmp_path):
    from simpact.planning.replan import ReplanConfig, demo_summary, plan_and_execute
    from simpact.worlds import registry
    from simpact.worlds.bridge import venvs

    d, exp = _load(name)
    world_name, _ = registry.parse_spec(exp["world"])
    if world_name in venvs.ENVS and not venvs.installed(world_name):
        pytest.skip(f"simpact worlds install {world_name}")
    with registry.make(exp["world"], seed=exp["seed"]) as world:
        s = demo_summary(
            plan_and_execute(
                world,
                _replay(name, d, exp),
                ReplanConfig(max_attempts=exp["attempts_max"], planner=_config(exp)),
                run_dir=tmp_path / "run",
            )
        )
    want = exp["demo"]
    assert (s["success"], s["attempts"], s["judge_success"]) == (
        want["success"],
        want["attempts"],
        want["judge_success"],
    )
