"""Action2Pose: the paper's deterministic mapping from symbolic actions to end-effector waypoints.

Each action yields exactly one waypoint (the TCP target after it). Translations are world-frame deltas;
ROTATE and ``move``'s roll/pitch/yaw pre-multiply the orientation by a world-frame rotation
``Rz(yaw) Ry(pitch) Rx(roll)``, so ROTATE changes the yaw about the world z axis only. LIFT and DESCEND
take the magnitude of ``delta_z`` (their direction is in the name). Durations come from the distance
and the speed limits in ``MotionLimits``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from pydantic import Field

from simpact.actions.primitives import (
    Action,
    Descend,
    Grasp,
    GripperControl,
    Lift,
    Move,
    MoveDelta,
    Push,
    Release,
    Rotate,
)
from simpact.core import geometry as geo
from simpact.core.types import GRIPPER_MAX_WIDTH_M, Frozen, GripperState, Pose, Waypoint, WorkspaceLimits
from simpact.errors import WorkspaceViolation


class MotionLimits(Frozen):
    """Speed limits that set each waypoint's duration (a Franka moves slower than its limits in practice)."""

    linear_speed_m_s: float = Field(0.12, gt=0)
    angular_speed_rad_s: float = Field(0.8, gt=0)
    gripper_speed_m_s: float = Field(0.1, gt=0)
    min_duration_s: float = Field(0.3, gt=0)
    grasp_settle_s: float = Field(0.3, ge=0)  # time for the grip force to build before the next motion


def _apply(action: Action, p: np.ndarray, q: np.ndarray, w: float) -> tuple[np.ndarray, np.ndarray, float]:
    if isinstance(action, Push):
        return p + [action.delta_x, action.delta_y, 0.0], q, w
    if isinstance(action, Lift):
        return p + [0.0, 0.0, abs(action.delta_z)], q, w
    if isinstance(action, Descend):
        return p - [0.0, 0.0, abs(action.delta_z)], q, w
    if isinstance(action, Move):
        return p + [action.delta_x, action.delta_y, action.delta_z], q, w
    if isinstance(action, Rotate):
        return p, geo.quat_normalize(geo.quat_multiply(geo.yaw_quat(action.delta_yaw), q)), w
    if isinstance(action, MoveDelta):
        dq = geo.rpy_to_quat(action.delta_roll, action.delta_pitch, action.delta_yaw)
        return p + [action.delta_x, action.delta_y, action.delta_z], geo.quat_normalize(geo.quat_multiply(dq, q)), w
    if isinstance(action, (Grasp, GripperControl)):
        return p, q, float(action.width)
    if isinstance(action, Release):
        return p, q, GRIPPER_MAX_WIDTH_M
    raise TypeError(f"not an action: {action!r}")


def action_to_waypoints(
    actions: Sequence[Action],
    start: GripperState | Pose,
    start_width_m: float | None = None,
    *,
    workspace: WorkspaceLimits | None = None,
    limits: MotionLimits = MotionLimits(),
) -> list[Waypoint]:
    """Map a symbolic action sequence to one world-frame TCP waypoint per action.

    Raises ``WorkspaceViolation`` (with the action index and a sentence the planner can show the VLM)
    if a waypoint leaves ``workspace``. The straight segment between two points inside the box stays
    inside, so checking the waypoints is enough.
    """
    if isinstance(start, GripperState):
        pose, w = start.pose, start.width_m
    else:
        pose, w = start, GRIPPER_MAX_WIDTH_M if start_width_m is None else start_width_m
    p, q = pose.p, pose.q
    w = min(float(w), GRIPPER_MAX_WIDTH_M)
    out: list[Waypoint] = []
    for i, a in enumerate(actions):
        p2, q2, w2 = _apply(a, p, q, w)
        if workspace is not None:
            why = workspace.violation(p2)
            if why:
                raise WorkspaceViolation(
                    f"action {i} {a} would move the gripper to ({p2[0]:.3f}, {p2[1]:.3f}, {p2[2]:.3f}): {why}",
                    raw=a.model_dump(),
                    index=i,
                )
        dur = max(
            limits.min_duration_s,
            float(np.linalg.norm(p2 - p)) / limits.linear_speed_m_s,
            geo.quat_angle(q, q2) / limits.angular_speed_rad_s,
        )
        if w2 != w:
            dur = max(dur, abs(w2 - w) / limits.gripper_speed_m_s + limits.grasp_settle_s)
        out.append(Waypoint(pose=Pose(position=tuple(p2), quat_wxyz=tuple(q2)), gripper_width_m=w2, duration_s=dur))
        p, q, w = p2, q2, w2
    return out
