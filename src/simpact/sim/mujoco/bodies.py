"""What a rigid success check reads from a MuJoCo state, as one frozen value: each named object's pose and speeds,
which objects touch each other or the gripper now, and which pairs touched during an execution.

A lab world reads its own model and the sim-versus-world benchmark reads the planner's model in a rollout's final
state; both hand the same kind of value to a task's pure check, so no check reads a live model.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from simpact.core.types import Pose
from simpact.sim.mujoco.builder import ModelIndex
from simpact.sim.mujoco.gl import mujoco

GRIPPER = "gripper"  # the name ``RigidBodies`` gives the hand and both fingers
GRIPPER_BODIES = ("hand", "finger_right", "finger_left")


@dataclass(frozen=True)
class RigidBodies:
    """The scene's rigid objects at one instant, by name. Poses are the body origins in the model's frame (w, x, y,
    z); speeds are (linear m/s, angular rad/s), zero for fixed objects; ``touching`` holds the pairs in contact now
    (``GRIPPER`` stands for the hand and fingers); ``touched`` maps "a|b" to whether a and b touched at any time
    during the execution that led here."""

    poses: Mapping[str, Pose]
    speeds: Mapping[str, tuple[float, float]]
    touching: frozenset[frozenset[str]]
    touched: Mapping[str, bool] = field(default_factory=dict)

    def pose(self, name: str) -> Pose:
        """The pose of object ``name``; KeyError names an object the state does not hold."""
        return self.poses[name]

    def in_contact(self, a: str, b: str) -> bool:
        """Whether objects (or the gripper) ``a`` and ``b`` touch now; False for a name the state does not hold."""
        return frozenset((a, b)) in self.touching

    def held(self, name: str) -> bool:
        """Whether the gripper (hand or fingers) touches object ``name`` now."""
        return self.in_contact(GRIPPER, name)

    def touched_during(self, a: str, b: str) -> bool:
        """Whether ``a`` and ``b`` touched at any time during the execution (False where it was not tracked)."""
        return bool(self.touched.get(f"{a}|{b}", False))


def read_bodies(model, data, index: ModelIndex, touched: Mapping[str, bool] | None = None) -> RigidBodies:
    """The ``RigidBodies`` of ``data`` (derived quantities and contacts as the last ``mj_forward`` or step left them)
    for every object of ``index``, with ``touched`` as the execution's contact record."""
    poses = {
        n: Pose(position=tuple(data.xpos[b]), quat_wxyz=tuple(data.xquat[b])) for n, b in index.object_body.items()
    }
    speeds = {}
    for name, adr in index.object_qvel.items():
        v = np.asarray(data.qvel[adr : adr + 6]) if adr >= 0 else np.zeros(6)
        speeds[name] = (float(np.linalg.norm(v[:3])), float(np.linalg.norm(v[3:])))
    name_of = {b: n for n, b in index.object_body.items()}
    for g in GRIPPER_BODIES:
        b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, g)
        if b >= 0:
            name_of[b] = GRIPPER
    n = data.ncon
    b1 = model.geom_bodyid[data.contact.geom1[:n]]
    b2 = model.geom_bodyid[data.contact.geom2[:n]]
    touching = frozenset(frozenset((name_of[x], name_of[y])) for x, y in zip(b1, b2) if x in name_of and y in name_of)
    return RigidBodies(poses, speeds, touching, dict(touched or {}))
