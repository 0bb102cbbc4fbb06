"""Contact and rest queries on a ground-truth world's current MuJoCo state, shared by the rigid task worlds."""

from __future__ import annotations

import numpy as np

from simpact.sim.mujoco.gl import mujoco

GRIPPER_BODIES = ("hand", "finger_right", "finger_left")


def body_ids(model, names) -> set[int]:
    ids = {mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n) for n in names}
    return {i for i in ids if i >= 0}


def in_contact(model, data, bodies_a, bodies_b) -> bool:
    """Whether any active contact joins a body named in ``bodies_a`` to one named in ``bodies_b``."""
    ia, ib = body_ids(model, bodies_a), body_ids(model, bodies_b)
    n = data.ncon
    if n == 0:
        return False
    b1 = model.geom_bodyid[data.contact.geom1[:n]]
    b2 = model.geom_bodyid[data.contact.geom2[:n]]
    return any((x in ia and y in ib) or (x in ib and y in ia) for x, y in zip(b1, b2))


def held_by_gripper(model, data, name: str) -> bool:
    """Whether the gripper (hand or fingers) touches object ``name`` now."""
    return in_contact(model, data, GRIPPER_BODIES, (name,))


def speeds(model, data, qvel_adr: int) -> tuple[float, float]:
    """(linear m/s, angular rad/s) speed of a free body whose velocity starts at ``qvel_adr``."""
    v = np.asarray(data.qvel[qvel_adr : qvel_adr + 6])
    return float(np.linalg.norm(v[:3])), float(np.linalg.norm(v[3:]))


def set_free_pose(world, name: str, position, quat_wxyz) -> None:
    """Put free object ``name`` at a pose with zero velocity and recompute derived quantities (for tests)."""
    a, va = world.index.object_qpos[name], world.index.object_qvel[name]
    world.data.qpos[a : a + 3] = position
    world.data.qpos[a + 3 : a + 7] = quat_wxyz
    world.data.qvel[va : va + 6] = 0.0
    mujoco.mj_forward(world.model, world.data)
