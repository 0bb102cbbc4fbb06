"""Every registered lab task: solvable by its reference, failed by its naive plan, observed like a real camera."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from simpact import lab
from simpact.core.observation import Observation
from simpact.sim.mujoco.render import OffscreenRenderer

TASKS = lab.names()


def _solve(task: str, seed: int, naive: bool):
    with lab.make(task, seed) as w:
        plan = w.naive_plan() if naive else w.reference_solution()
        for i, p in enumerate(plan):
            assert w.scene.workspace.violation(p.pose.position) is None, f"waypoint {i} leaves the workspace"
        return w.execute(plan)


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("task", TASKS)
def test_reference_solution_succeeds_and_naive_plan_fails(task, seed):
    """The scripted expert solves the world and the naive plan fails (execution time: benchmarks/lab_execution.py)."""
    ref = _solve(task, seed, naive=False)
    assert ref.verdict.success, ref.verdict.reason
    naive = _solve(task, seed, naive=True)
    assert not naive.verdict.success, naive.verdict.reason


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(10))
@pytest.mark.parametrize("task", TASKS)
def test_reference_and_naive_on_ten_development_seeds(task, seed):
    """Seeds 0-9: the reference succeeds and the naive plan fails."""
    assert _solve(task, seed, naive=False).verdict.success
    assert not _solve(task, seed, naive=True).verdict.success


@pytest.mark.parametrize("task", TASKS)
def test_observation_has_camera_shapes_units_and_table_on_plane(task):
    """RGB uint8 640x480, depth float32 metres, and table pixels back-project onto z = 0 within 5 mm."""
    with lab.make(task, 3) as w:
        obs = w.observe()
        K = obs.camera.intrinsics
        assert obs.rgb.shape == (K.height, K.width, 3) == (480, 640, 3) and obs.rgb.dtype == np.uint8
        assert obs.depth_m.shape == (480, 640) and obs.depth_m.dtype == np.float32
        valid = obs.depth_m[np.isfinite(obs.depth_m)]
        assert 0.3 < np.median(valid) < 2.0  # metres, not millimetres
        assert obs.instruction == w.instruction
        with OffscreenRenderer(w.model, K.width, K.height) as r:
            seg = r.segmentation(w.data, w.camera.name)
        # Table pixels: the world body (table and floor) where the pixel's ray meets z = 0 on the table top.
        T = obs.camera.T
        u, v = np.meshgrid(np.arange(K.width) + 0.5, np.arange(K.height) + 0.5)
        rays = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones_like(u)], -1) @ T[:3, :3].T
        hit = T[:3, 3] - T[2, 3] / rays[..., 2:3] * rays
        t = w.scene.table
        on_top = (np.abs(hit[..., 0] - t.center_xy_m[0]) < t.size_xy_m[0] / 2 - 0.02) & (
            np.abs(hit[..., 1] - t.center_xy_m[1]) < t.size_xy_m[1] / 2 - 0.02
        )
        table = (seg == 0) & on_top & np.isfinite(obs.depth_m)
        assert table.sum() > 10000
        z = obs.points_world()[..., 2][table]
        np.testing.assert_allclose(np.median(z), 0.0, atol=0.005)


@pytest.mark.parametrize("task", TASKS)
def test_randomization_is_seeded_and_deterministic(task):
    """The same seed gives the same observation; another seed gives a different one."""
    with lab.make(task, 5) as a, lab.make(task, 5) as b, lab.make(task, 6) as c:
        oa, ob, oc = a.observe(), b.observe(), c.observe()
    np.testing.assert_array_equal(oa.rgb, ob.rgb)
    np.testing.assert_array_equal(np.nan_to_num(oa.depth_m), np.nan_to_num(ob.depth_m))
    assert oa.camera == ob.camera
    assert not np.array_equal(oa.rgb, oc.rgb)


def test_observation_carries_only_camera_robot_and_instruction_fields():
    """An Observation holds rgb, depth, camera, instruction, gripper, workspace and the robot base pose, nothing
    of the ground truth."""
    assert {f.name for f in dataclasses.fields(Observation)} == {
        "rgb",
        "depth_m",
        "camera",
        "instruction",
        "gripper",
        "workspace",
        "robot_base",
    }
    with lab.make(TASKS[0], 0) as w:
        obs = w.observe()
    assert set(vars(obs)) == {"rgb", "depth_m", "camera", "instruction", "gripper", "workspace", "robot_base"}


@pytest.mark.parametrize("task", TASKS)
def test_every_task_has_one_to_three_distractors(task):
    """Each seed places between one and three distractor objects."""
    for seed in range(4):
        with lab.make(task, seed) as w:
            n = sum(o.name.startswith("distractor_") for o in w.scene.objects)
        assert 1 <= n <= 3, (seed, n)
