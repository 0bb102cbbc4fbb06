"""Perception on lab observations (development seeds only): every task object found within tolerance, no
distractor in the scene, and the perceived scene at rest in the simulator (nothing floats or interpenetrates)."""

from functools import cache

import numpy as np
import pytest

from simpact.core.types import Waypoint
from simpact.lab import make, names
from simpact.perception.accuracy import compare
from simpact.perception.pipeline import perceive

DEV_SEEDS = (0, 1)  # lab seeds 0-99 are for development; never test or tune on 100+
POSITION_TOL_M = 0.02
SIZE_TOL_REL = 0.15
REST_DRIFT_M = 0.003


@cache
def _perceived(task: str, seed: int):
    with make(task, seed) as world:
        obs = world.observe()
        truth = world.ground_truth()
        others = {
            o.name: world.object_pose(o.name).position[:2]
            for o in world.scene.objects
            if o.name not in world.task_objects
        }
    return perceive(obs), truth, others


@pytest.mark.parametrize("seed", DEV_SEEDS)
@pytest.mark.parametrize("task", names())
def test_perception_finds_every_task_object_within_tolerance(task, seed):
    """Each task object is matched within 2 cm and 15 % size, and no distractor enters the scene."""
    p, truth, others = _perceived(task, seed)
    acc = compare(p.scene, truth, others, p.rope_free_end)
    missed = [e.truth for e in acc.objects if e.perceived is None]
    assert not missed, f"{task} seed {seed}: missed {missed}; perceived {[o.name for o in p.scene.objects]}"
    for e in acc.objects:
        assert e.position_m < POSITION_TOL_M, f"{task} seed {seed}: {e}"
        if e.size_rel is not None:
            assert e.size_rel < SIZE_TOL_REL, f"{task} seed {seed}: {e}"
    assert acc.distractors_in_scene == (), f"{task} seed {seed}: distractors {acc.distractors_in_scene} in the scene"


@pytest.mark.parametrize("task", names())
def test_perceived_rigid_objects_rest_on_the_table_without_overlap(task):
    """Every perceived rigid object's bottom is at z = 0 and no two footprints' boxes overlap in 3D."""
    from simpact.core import geometry as geo

    p, _, _ = _perceived(task, DEV_SEEDS[0])
    objs = [o for o in p.scene.objects if not o.fixed]
    for o in objs:
        np.testing.assert_allclose(o.pose.position[2] - o.size_m[2] / 2, 0.0, atol=1e-6, err_msg=o.name)
    for i, a in enumerate(objs):
        for b in objs[i + 1 :]:
            # Separating-axis test of the two upright boxes' footprints (rectangles in xy).
            corners = []
            for o in (a, b):
                R = geo.quat_to_matrix(np.array(o.pose.quat_wxyz))[:2, :2]
                s = np.array(o.size_m[:2]) / 2
                corners.append(np.array([[i, j] for i in (-1, 1) for j in (-1, 1)]) * s @ R.T + o.pose.position[:2])
            axes = [c[1] - c[0] for c in corners] + [c[2] - c[0] for c in corners]
            separated = any(
                max(corners[0] @ ax) <= min(corners[1] @ ax) + 1e-9
                or max(corners[1] @ ax) <= min(corners[0] @ ax) + 1e-9
                for ax in axes
            )
            assert separated, f"{task}: {a.name} and {b.name} overlap"


@pytest.mark.parametrize("task", names())
def test_a_perceived_lab_scene_rolled_out_with_no_actions_stays_at_rest(task):
    """Rolling the perceived scene out with the gripper held still moves no rigid object more than 3 mm."""
    from simpact.sim.mujoco import MujocoSimulator

    p, _, _ = _perceived(task, DEV_SEEDS[0])
    scene = p.scene.model_copy(update={"deformables": ()})  # the rigid simulator carries the rigid part
    g = scene.gripper
    hold = Waypoint(pose=g.start, gripper_width_m=g.start_width_m, duration_s=0.5)
    with MujocoSimulator(scene) as sim:
        r = sim.rollout(sim.initial_state(), [hold])
    assert r.ok, r.failure
    for o in scene.objects:
        moved = np.linalg.norm(np.array(r.final.objects[o.name].position_m) - np.array(o.pose.position))
        assert moved < REST_DRIFT_M, f"{task}: {o.name} drifted {moved * 1000:.1f} mm from its perceived pose"


def test_the_rest_check_catches_an_interpenetrating_scene():
    """The same rollout moves an object by more than 3 mm when it starts 1 cm inside a neighbour: the check bites."""
    from simpact.core.types import Pose
    from simpact.sim.mujoco import MujocoSimulator

    p, _, _ = _perceived("non_toppling_push", DEV_SEEDS[0])  # two boxes side by side
    scene = p.scene.model_copy(update={"deformables": ()})
    a, b = scene.objects[0], scene.objects[1]
    x = b.pose.position[0] - (b.size_m[0] + a.size_m[0]) / 2 + 0.01
    moved_a = a.model_copy(
        update={"pose": Pose(position=(x, *b.pose.position[1:2], a.pose.position[2]), quat_wxyz=b.pose.quat_wxyz)}
    )
    scene = scene.model_copy(update={"objects": (moved_a, *scene.objects[1:])})
    g = scene.gripper
    with MujocoSimulator(scene) as sim:
        r = sim.rollout(sim.initial_state(), [Waypoint(pose=g.start, gripper_width_m=g.start_width_m, duration_s=0.5)])
    drift = max(
        np.linalg.norm(np.array(r.final.objects[o.name].position_m) - np.array(o.pose.position))
        for o in scene.objects[:2]
    )
    assert drift > REST_DRIFT_M
