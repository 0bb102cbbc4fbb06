"""The ``simpact lab`` commands print one JSON object and write the documented observation directory."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from simpact import lab
from simpact.cli.main import main
from simpact.core.observation import Observation
from simpact.errors import RegistryError


def _json(args):
    r = CliRunner().invoke(main, args)
    assert r.exit_code == 0, r.output
    return json.loads(r.output)


def test_lab_list_names_every_registered_task():
    """`lab list --json` lists every registered task with its instruction."""
    assert sorted(_json(["lab", "list", "--json"])["tasks"]) == lab.names()


def test_the_seven_builtin_tasks_are_registered_from_the_explicit_list_and_names_stay_unique():
    """lab.tasks.TASKS is what the registry holds; registering a built-in name again raises, naming it."""
    from simpact.lab.tasks import TASKS

    assert len(TASKS) == 7 and lab.names() == sorted(world.name for world in TASKS)
    with pytest.raises(RegistryError, match="'pivoting' is already registered"):
        lab.register("pivoting", TASKS[0])


def test_lab_observe_writes_a_loadable_observation_directory(tmp_path):
    """`lab observe` writes rgb.png, depth.npy, camera.json, instruction.txt and robot.json."""
    out = tmp_path / "obs"
    _json(["lab", "observe", "pivoting", "--seed", "2", "--out", str(out), "--json"])
    assert {p.name for p in out.iterdir()} == {"rgb.png", "depth.npy", "camera.json", "instruction.txt", "robot.json"}
    assert Observation.load(out).instruction == "Make the red pocky box lean vertically against the brown box."


def test_lab_solve_then_execute_the_saved_plan_agree(tmp_path):
    """The reference plan saved by `lab solve` succeeds again through `lab execute --plan`."""
    plan = tmp_path / "plan.json"
    solved = _json(["lab", "solve", "bowl_stacking", "--seed", "4", "--save-plan", str(plan), "--json"])
    assert solved["success"] and set(solved) >= {"success", "reason", "metrics", "seconds"}
    run = _json(["lab", "execute", "bowl_stacking", "--seed", "4", "--plan", str(plan), "--json"])
    assert run["success"], run["reason"]


def test_lab_solve_naive_fails():
    """`lab solve --naive` runs the naive plan, which fails."""
    assert not _json(["lab", "solve", "avoid_obstacle", "--seed", "1", "--naive", "--json"])["success"]


def test_lab_unknown_task_lists_valid_ones():
    """An unknown task name exits 2 with a JSON error naming the valid tasks."""
    r = CliRunner().invoke(main, ["lab", "solve", "nope", "--json"])
    assert r.exit_code == 2 and "valid: avoid_obstacle" in json.loads(r.output)["message"]
