"""Sim-versus-world agreement (``simpact.bench.agreement``): counted, matched and judged by the lab's own condition.

Lab worlds here use development seeds only (0-99)."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

from simpact.bench.agreement import (
    Confusion,
    PlanCheck,
    axis_permutation,
    check_run,
    confusion_of,
    figures,
    simulated_rigid_verdict,
    summary_rows,
)
from simpact.core import geometry as geo
from simpact.core.frames import TableFrame
from simpact.core.scene import SceneSpec
from simpact.core.types import Pose
from simpact.lab import make
from simpact.planning.rundir import planned_rollouts, save_rollout_dir
from simpact.sim.mujoco import MujocoSimulator
from simpact.sim.protocol import RecordOptions

# non_toppling_push's cartons as perception names them: its own names, in another order than the lab's.
PERCEIVED_NAMES = {
    "white_carton": "white_carton",
    "carton_1": "other_carton_2",
    "carton_2": "other_carton_0",
    "carton_3": "other_carton_1",
}


def _check(sim, world, task="t", chosen=False, recorded=None) -> PlanCheck:
    return PlanCheck(
        task=task,
        seed=0,
        rollout_dir="rollouts/0000",
        stage="sample",
        chosen=chosen,
        sim_success=sim,
        sim_reason="",
        world_success=world,
        world_reason="",
        rigid_error_m=0.01,
        rigid_error_max_m=0.02,
        shape_error_m=None,
        world_seconds=1.0,
        recorded_world_success=recorded,
    )


def _perceived_scene(world, names: dict[str, str], poses: dict[str, Pose] | None = None) -> SceneSpec:
    """What perception would give for ``world``: its task objects at their settled poses under other names, no
    distractors, the planner's time step."""
    objects = [
        o.model_copy(update={"name": names[o.name], "pose": (poses or {}).get(o.name, world.object_pose(o.name))})
        for o in world.scene.objects
        if o.name in names
    ]
    return world.scene.model_copy(update={"objects": tuple(objects), "timestep_s": 0.002})


def _rollout(scene: SceneSpec, waypoints):
    names = ["gripper", *scene.object_names]
    pairs = tuple(itertools.combinations(names, 2))
    sim = MujocoSimulator(scene)
    try:
        return sim.rollout(sim.initial_state(), list(waypoints), RecordOptions(screenshots=False, contact_pairs=pairs))
    finally:
        sim.close()


# --- counting -----------------------------------------------------------------------------------------------
def test_the_confusion_puts_each_pair_in_its_cell_and_agreement_is_the_diagonal_over_the_total():
    c = Confusion.of(
        [(True, True), (True, True), (True, False), (False, True), (False, False), (False, False), (False, False)]
    )
    assert (c.sim_ok_world_ok, c.sim_ok_world_fail, c.sim_fail_world_ok, c.sim_fail_world_fail) == (2, 1, 1, 3)
    assert c.total == 7 and c.agreement == pytest.approx(5 / 7)
    assert Confusion().agreement is None


def test_plans_whose_simulated_verdict_could_not_be_measured_are_left_out_of_the_confusion_but_counted():
    checks = [_check(True, True, "a"), _check(None, False, "a"), _check(False, True, "b")]
    c = confusion_of(checks)
    assert (c.total, c.sim_ok_world_ok, c.sim_fail_world_ok) == (2, 1, 1)
    rows = {r[0]: r for r in summary_rows(checks, ["a", "b"])}
    assert rows["a"][1:8] == [2, 1, 0, 0, 0, "100 %", 1]
    assert rows["all"][1:8] == [3, 1, 0, 1, 0, "50 %", 1]


def test_the_figures_count_per_task_and_overall_and_check_replays_of_the_executed_plan():
    checks = [
        _check(True, True, "a", chosen=True, recorded=True),
        _check(False, False, "a"),
        _check(True, False, "b", chosen=True, recorded=True),
    ]
    f = figures(checks, ["a", "b"])
    assert (f["a_agreement"], f["b_agreement"], f["all_agreement"]) == (1.0, 0.0, round(2 / 3, 4))
    assert (f["all_sim_ok_world_fail"], f["all_plans"]) == (1, 3)
    assert f["a_chosen_replays_matching_recorded"] == "1/1" and f["all_chosen_replays_matching_recorded"] == "1/2"
    json.dumps(f)  # the last line of the script


# --- matching and frames ------------------------------------------------------------------------------------------
def test_a_box_perceived_with_its_long_axis_as_y_is_put_in_the_labs_axis_order():
    P = axis_permutation((0.075, 0.15, 0.024), (0.15, 0.075, 0.024))
    assert np.linalg.det(P) == pytest.approx(1.0)
    assert np.abs(P.T) @ np.array([0.075, 0.15, 0.024]) == pytest.approx([0.15, 0.075, 0.024])
    R = geo.quat_to_matrix(np.asarray(Pose.from_xyz_rpy((0, 0, 0), yaw=0.3).quat_wxyz))
    assert (R @ P)[:, 0] == pytest.approx(R[:, 1]) or (R @ P)[:, 0] == pytest.approx(-R[:, 1])
    assert (R @ P)[:, 2] == pytest.approx(R[:, 2])  # the upright axis keeps its sign: tilts stay tilts
    assert axis_permutation((0.07, 0.07, 0.2), (0.08, 0.08, 0.22)) @ np.ones(3) == pytest.approx(np.ones(3))


# --- the lab's condition on the simulated state -------------------------------------------------------------------
@pytest.fixture(scope="module")
def push_world():
    with make("non_toppling_push", seed=3) as w:
        yield w


@pytest.mark.parametrize("plan, success", [("reference_solution", True), ("naive_plan", False)])
def test_the_labs_own_push_check_judges_the_simulated_final_state(push_world, plan, success):
    """The lab's reference push (low) succeeds and its naive push (high) topples the carton in the planner's
    simulation too; the check finds the cartons under perception's names."""
    scene = _perceived_scene(push_world, PERCEIVED_NAMES)
    rollout = _rollout(scene, getattr(push_world, plan)())
    names = {v: k for k, v in PERCEIVED_NAMES.items()}
    v = simulated_rigid_verdict(push_world, scene, TableFrame.identity(), rollout, names)
    assert v.success is success, v.reason
    assert ("toppled" in v.reason) is not success


def test_a_check_that_needs_an_object_perception_missed_cannot_be_applied(push_world):
    names = {k: v for k, v in PERCEIVED_NAMES.items() if k != "carton_3"}
    scene = _perceived_scene(push_world, names)
    rollout = _rollout(scene, push_world.reference_solution()[:1])
    with pytest.raises(KeyError):
        simulated_rigid_verdict(push_world, scene, TableFrame.identity(), rollout, {v: k for k, v in names.items()})


def test_the_pivoting_check_reads_the_red_boxs_long_axis_whichever_axis_perception_made_it():
    """A red box standing on its end, perceived with its long axis as its y axis: the lab's check (long axis
    within 20 degrees of vertical, then touching the brown box) must see it standing, not lying."""
    with make("pivoting", seed=2) as world:
        red = world.scene.object("red_box")
        L, W, T = red.size_m
        p = world.object_pose("red_box").p
        # Perceived: size (W, L, T), the long (y) axis vertical: roll the box 90 degrees about its x axis.
        standing = Pose.from_xyz_rpy((p[0], p[1], L / 2 + 0.001), roll=np.pi / 2, yaw=0.4)
        names = {"red_box": "red_pocky_box", "brown_box": "brown_box_0"}
        scene = _perceived_scene(world, names, {"red_box": standing})
        scene = scene.model_copy(
            update={
                "objects": tuple(
                    o.model_copy(update={"size_m": (W, L, T)}) if o.name == "red_pocky_box" else o
                    for o in scene.objects
                )
            }
        )
        rollout = _rollout(scene, [world.reference_solution()[0]])  # the gripper stays well above
        v = simulated_rigid_verdict(world, scene, TableFrame.identity(), rollout, {b: a for a, b in names.items()})
    assert not v.success
    assert v.metrics["long_axis_from_vertical_deg"] < 5.0, v.reason
    assert "does not lean" in v.reason


# --- a whole run directory ----------------------------------------------------------------------------------
def test_every_plan_of_a_run_is_executed_in_the_lab_and_compared_with_its_simulated_verdict(tmp_path):
    """A run directory written by hand (a perceived scene; the lab's reference push proposed twice and simulated
    into two directories, as parallel workers do, then its naive push, chosen): each distinct plan is executed
    once in a fresh lab world and both land on the diagonal."""
    seed = 3
    with make("non_toppling_push", seed=seed) as world:
        scene = _perceived_scene(world, PERCEIVED_NAMES)
        reference, naive = _rollout(scene, world.reference_solution()), _rollout(scene, world.naive_plan())
    (tmp_path / "scene").mkdir()
    scene.save(tmp_path / "scene" / "scene.json")
    (tmp_path / "frame.json").write_text(json.dumps(TableFrame.identity().to_json()))
    for i, (key, rollout) in enumerate([("ref", reference), ("naive", naive), ("ref", reference)]):
        save_rollout_dir(tmp_path / "rollouts" / f"{i:04d}", key, rollout, scene.object_names, "20260101_000000", None)
    history = [
        {"index": 0, "stage": "sample", "rollout_dir": "rollouts/0002"},
        {"index": 1, "stage": "optimize", "rollout_dir": "rollouts/0001"},
        {"index": 2, "stage": "sample", "rollout_dir": "rollouts/0002"},
    ]
    (tmp_path / "result.json").write_text(json.dumps({"chosen_index": 1, "history": history}))
    (tmp_path / "attempt.json").write_text(json.dumps({"world_verdict": {"success": False}}))

    plans = planned_rollouts(tmp_path)
    assert [(r.stage, r.chosen, r.proposals) for r in plans] == [("sample", False, 2), ("optimize", True, 1)]
    checks = check_run("non_toppling_push", seed, tmp_path)
    assert [(c.sim_success, c.world_success) for c in checks] == [(True, True), (False, False)]
    assert checks[1].chosen and checks[1].recorded_world_success is False
    assert checks[0].rigid_error_m is not None and checks[0].rigid_error_m <= checks[0].rigid_error_max_m < 0.03
    c = confusion_of(checks)
    assert (c.sim_ok_world_ok, c.sim_fail_world_fail, c.agreement) == (1, 1, 1.0)
    assert figures(checks, ["non_toppling_push"])["all_proposals"] == 3
