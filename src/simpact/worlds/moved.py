"""Any world seen in a moved world frame: the test that simpact works in a frame that is not the world's own.

``MovedFrame(world, T_new_old)`` presents ``world`` as if its world frame were moved: every world-frame quantity
of an observation (camera extrinsics, gripper pose, robot base, workspace) is mapped by ``T_new_old``, and every
waypoint to execute is mapped back by its inverse before the inner world tracks it. A planner that is correct in
any frame gives the same motions, and the same outcomes, in both.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from simpact.core import geometry as geo
from simpact.core.frames import TableFrame
from simpact.core.observation import Observation
from simpact.core.types import GripperState, Pose, Waypoint
from simpact.errors import ConfigError
from simpact.worlds.protocol import Execution, Verdict, world_verdict


def frame_move(
    x: float = 0.0,
    y: float = 0.0,
    z: float = 0.0,
    yaw_deg: float = 0.0,
    *,
    roll_deg: float = 0.0,
    pitch_deg: float = 0.0,
) -> np.ndarray:
    """``T_new_old`` (4, 4): a translation (metres) after a rotation (degrees; roll and pitch tilt the world's z
    away from gravity, as a calibration error would)."""
    R = geo.rpy_to_matrix(math.radians(roll_deg), math.radians(pitch_deg), math.radians(yaw_deg))
    return geo.make_transform(R, np.array([x, y, z], float))


def parse_move(spec: str) -> np.ndarray:
    """``"x,y,z[,yaw_deg]"`` (metres, degrees) -> ``T_new_old``."""
    try:
        vals = [float(v) for v in spec.split(",")]
    except ValueError:
        vals = []
    if len(vals) not in (3, 4):
        raise ConfigError(f"a frame move is 'x,y,z' or 'x,y,z,yaw_deg' (metres, degrees), got {spec!r}")
    return frame_move(*vals)


class MovedFrame:
    """``world`` with its world frame moved by ``T_new_old`` (new-frame coordinates = T_new_old @ old)."""

    def __init__(self, world: Any, T_new_old: np.ndarray):
        self.inner = world
        self.T_new_old = np.asarray(T_new_old, float)
        if not geo.is_rigid_transform(self.T_new_old):
            raise ConfigError("a frame move must be a rigid 4x4 transform")
        # A TableFrame whose "world" is the inner (old) frame and whose "table" is the moved (new) one.
        self._frame = TableFrame(geo.invert_transform(self.T_new_old), source="moved frame", decimals=None)

    @property
    def instruction(self) -> str:
        return self.inner.instruction

    def __getattr__(self, name: str) -> Any:  # name, seed, task_objects, ... of the inner world
        return getattr(self.inner, name)

    def move_observation(self, obs: Observation) -> Observation:
        """The inner world's observation with every world-frame quantity in the moved frame."""
        moved = self._frame.observation_to_table(obs, exact_workspace=True)  # the robot's very box, turned
        base = obs.robot_base if obs.robot_base is not None else Pose()  # the inner world frame is its robot base
        return replace(moved, robot_base=Pose.from_matrix(self.T_new_old @ base.as_matrix()))

    def observe(self) -> Observation:
        return self.move_observation(self.inner.observe())

    def execute(self, waypoints: Sequence[Waypoint]) -> Execution:
        old = self._frame.waypoints_to_world(waypoints)
        ex = self.inner.execute(list(old))
        obs = self.move_observation(ex.observation) if ex.observation is not None else None
        return replace(ex, observation=obs)

    def verdict(self) -> Verdict | None:
        return world_verdict(self.inner)

    def gripper_state(self) -> GripperState:
        g = self.inner.gripper_state()
        return g.model_copy(update={"pose": self._frame.pose_to_table(g.pose)})

    def close(self) -> None:
        self.inner.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
