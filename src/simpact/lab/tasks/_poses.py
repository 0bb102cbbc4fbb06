"""Putting a ground-truth world's free object at a chosen pose, for the tests of the rigid tasks' checks."""

from __future__ import annotations

from simpact.sim.mujoco.gl import mujoco


def set_free_pose(world, name: str, position, quat_wxyz) -> None:
    """Put free object ``name`` at a pose with zero velocity and recompute derived quantities (for tests)."""
    a, va = world.index.object_qpos[name], world.index.object_qvel[name]
    world.data.qpos[a : a + 3] = position
    world.data.qpos[a + 3 : a + 7] = quat_wxyz
    world.data.qvel[va : va + 6] = 0.0
    mujoco.mj_forward(world.model, world.data)
