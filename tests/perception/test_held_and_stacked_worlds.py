"""Held and stacked objects perceived after executing in the benchmark worlds, against their ground truth: Meta-World's
puck lifted in the Sawyer's jaws, ManiSkill's cube lifted (PickCube) and its red cube stacked on the green one
(StackCube). Slow (a bridge to each benchmark's own venv); needs ``simpact worlds install metaworld`` /
``maniskill``. Development seeds only."""

from __future__ import annotations

import numpy as np
import pytest

from simpact.core.types import Pose, Waypoint
from simpact.perception.pipeline import perceive
from simpact.perception.remembered import known_objects
from simpact.worlds.bridge import venvs

pytestmark = pytest.mark.slow
TOL_M = 0.005


def _wp(p, quat, width: float, duration_s: float = 1.5) -> Waypoint:
    return Waypoint(
        pose=Pose(position=tuple(float(v) for v in p), quat_wxyz=quat), gripper_width_m=width, duration_s=duration_s
    )


def _perceive_after(world, plan_of):
    """Perceive, execute ``plan_of(observation, ground truth)`` (world-frame waypoints), perceive the outcome with
    the objects as first perceived; returns both perceived scenes, the execution and the ground truth after."""
    obs = world.observe()
    before = perceive(obs)
    ex = world.execute(plan_of(obs, world.ground_truth()))
    assert ex.failure is None, ex.failure
    after = perceive(ex.observation, queries=before.queries, frame=before.frame, known=known_objects(before.scene))
    return before, after, ex, world.ground_truth()


def _world_size(ps, o) -> tuple[np.ndarray, float]:
    """A perceived object's sorted footprint and height (the scenes are gravity-aligned)."""
    return np.sort(np.asarray(o.size_m[:2])), float(o.size_m[2])


@pytest.mark.skipif(not venvs.installed("metaworld"), reason="simpact worlds install metaworld")
@pytest.mark.parametrize("seed", [1, 2])
def test_a_meta_world_puck_lifted_in_the_jaws_is_its_own_size(seed):
    """pick-place: the puck grasped and lifted 10 cm comes back 4 cm across and 4 cm tall (within 5 mm), hanging
    from the gripper at its true place."""
    from simpact.worlds import registry

    def lift(obs, gt):
        p, q = np.asarray(gt[0]["position_m"], float), obs.gripper.pose.quat_wxyz
        return [_wp(p + [0, 0, 0.06], q, 0.09), _wp(p, q, 0.09), _wp(p, q, 0.0), _wp(p + [0, 0, 0.1], q, 0.0, 2.0)]

    with registry.make("metaworld:pick-place", seed=seed) as world:
        world.reset(seed)
        _, after, _, gt = _perceive_after(world, lift)
    (puck,) = after.scene.objects
    footprint, height = _world_size(after, puck)
    np.testing.assert_allclose(footprint, np.sort(gt[0]["size_m"][:2]), atol=TOL_M)
    assert abs(height - gt[0]["size_m"][2]) < TOL_M, height
    assert after.objects[0].support == "gripper"
    where = after.frame.pose_to_world(puck.pose).position
    assert np.linalg.norm(np.subtract(where, gt[0]["position_m"])) < TOL_M, (where, gt[0]["position_m"])


def _maniskill_missing() -> bool:
    return not venvs.installed("maniskill") or not venvs.vulkan_env_file().exists()


@pytest.mark.skipif(_maniskill_missing(), reason="simpact worlds install maniskill")
def test_a_maniskill_red_cube_stacked_on_the_green_one_keeps_each_cubes_size():
    """StackCube, two development seeds: after the red cube is put on the green one, each cube is within 5 mm of its
    ground-truth size and place, and the red one rests on the green one."""
    from simpact.worlds.bridge.maniskill.world import ManiSkillWorld

    def stack(obs, gt):
        a, b = (np.asarray(g["position_m"], float) for g in gt[:2])
        q, top = obs.gripper.pose.quat_wxyz, b + [0, 0, (gt[0]["size_m"][2] + gt[1]["size_m"][2]) / 2 + 0.003]
        return [
            *(_wp(a + [0, 0, 0.08], q, 0.08), _wp(a, q, 0.08), _wp(a, q, 0.0), _wp(a + [0, 0, 0.1], q, 0.0)),
            *(_wp(b + [0, 0, 0.1], q, 0.0), _wp(top, q, 0.0), _wp(top, q, 0.08), _wp(top + [0, 0, 0.06], q, 0.08)),
        ]

    with ManiSkillWorld("StackCube-v1", seed=1) as world:
        for seed in (1, 3):
            world.reset(seed)
            _, after, ex, gt = _perceive_after(world, stack)
            assert ex.verdict.success, ex.verdict.reason
            objs = {o.name: o for o in after.scene.objects}
            assert set(objs) == {"red_cube", "green_cube"}, set(objs)
            for name, truth in zip(("red_cube", "green_cube"), gt[:2], strict=True):
                footprint, height = _world_size(after, objs[name])
                want = np.sort(truth["size_m"][:2])
                np.testing.assert_allclose(footprint, want, atol=TOL_M, err_msg=f"{seed} {name}")
                assert abs(height - truth["size_m"][2]) < TOL_M, (seed, name, height)
                where = after.frame.pose_to_world(objs[name].pose).position
                assert np.linalg.norm(np.subtract(where, truth["position_m"])) < TOL_M, (seed, name, where)
            assert {d.name: d.support for d in after.objects}["red_cube"] == "green_cube"


@pytest.mark.skipif(_maniskill_missing(), reason="simpact worlds install maniskill")
def test_a_maniskill_cube_lifted_in_the_jaws_is_its_own_size():
    """PickCube, two development seeds: the cube grasped and lifted 10 cm comes back within 5 mm of its ground-truth
    size and place, hanging from the gripper (a jaw hides part of it: the size before the lift completes it)."""
    from simpact.worlds.bridge.maniskill.world import ManiSkillWorld

    def lift(obs, gt):
        a, q = np.asarray(gt[0]["position_m"], float), obs.gripper.pose.quat_wxyz
        return [_wp(a + [0, 0, 0.08], q, 0.08), _wp(a, q, 0.08), _wp(a, q, 0.0), _wp(a + [0, 0, 0.1], q, 0.0, 2.0)]

    with ManiSkillWorld("PickCube-v1", seed=1) as world:
        for seed in (1, 3):
            world.reset(seed)
            _, after, _, gt = _perceive_after(world, lift)
            (cube,) = after.scene.objects
            footprint, height = _world_size(after, cube)
            np.testing.assert_allclose(footprint, np.sort(gt[0]["size_m"][:2]), atol=TOL_M, err_msg=str(seed))
            assert abs(height - gt[0]["size_m"][2]) < TOL_M, (seed, height)
            where = after.frame.pose_to_world(cube.pose).position
            assert np.linalg.norm(np.subtract(where, gt[0]["position_m"])) < TOL_M, (seed, where)
            assert after.objects[0].support == "gripper"
