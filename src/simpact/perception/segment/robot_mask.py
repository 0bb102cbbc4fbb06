"""The robot in view: the gripper's self-filter at its proprioceptive pose, and the rules that tell the rest of a
robot (links joined to the hand or the base, or hanging over empty space) from an object."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from simpact.core import geometry as geo
from simpact.core.observation import Observation
from simpact.core.types import GripperState
from simpact.perception.segment.clusters import Cluster, SegmenterConfig, _voxel_components
from simpact.perception.segment.held import INNER_FACE_M, gap_slab, holds_something
from simpact.perception.segment.supports import free_below


def _gripper_boxes(gripper: GripperState, wrist_m: float = 0.5) -> tuple[list, list]:
    """The jaws' boxes and the palm's and wrist column's boxes at the proprioceptive TCP pose and width."""
    from simpact.sim import gripper_geometry as gg

    R = geo.quat_to_matrix(np.asarray(gripper.pose.quat_wxyz, float))
    p = np.asarray(gripper.pose.position, float)
    palm = np.asarray(gg.PALM_HALF_EXTENTS_M, float)
    wrist_half = np.array([palm[0], palm[1], wrist_m / 2])
    jaws = gg.finger_boxes(p, gripper.pose.quat_wxyz, gripper.width_m, gripper.tool)
    hand = [
        gg.OrientedBox(p + R @ np.array([0.0, 0.0, gg.PALM_Z_CENTER_M]), R, palm),
        gg.OrientedBox(p + R @ np.array([0.0, 0.0, gg.PALM_Z_CENTER_M - palm[2] - wrist_m / 2]), R, wrist_half),
    ]
    return jaws, hand


def _in_boxes(P: np.ndarray, boxes, margin_m: float) -> np.ndarray:
    hit = np.zeros(len(P), bool)
    for b in boxes:
        D = P - b.center_m
        inside = np.ones(len(P), bool)
        for k in range(3):  # one axis at a time: (N, 3) @ (3, 3) is slow in numpy
            inside &= np.abs(np.einsum("ij,j->i", D, b.R_world_box[:, k])) <= b.half_extents_m[k] + margin_m
        hit |= inside
    return hit


def robot_points(
    points_world: np.ndarray, gripper: GripperState, margin_m: float = 0.01, wrist_m: float = 0.5
) -> np.ndarray:
    """Which points (N, 3), world metres, lie on the robot: within ``margin_m`` of the palm or a jaw at the
    proprioceptive TCP pose and width, or in the column ``wrist_m`` long above the palm (the wrist and arm). When
    the gripper holds something (``held.holds_something``), the jaws' margin stops at their inner faces: what lies
    between them is the held object's, cut only by the fingers' own boxes (and the palm's margin)."""
    P = np.asarray(points_world, float)
    jaws, hand = _gripper_boxes(gripper, wrist_m)
    hit = _in_boxes(P, [*jaws, *hand], margin_m)
    if margin_m > 0 and hit.any() and holds_something(P, gripper):
        cut = np.flatnonzero(hit)
        spare = gap_slab(P[cut], gripper) & ~_in_boxes(P[cut], jaws, INNER_FACE_M) & ~_in_boxes(P[cut], hand, margin_m)
        hit[cut[spare]] = False
    return hit


def grip_box(gripper: GripperState, margin_m: float = 0.01):
    """The space between the jaws (an oriented box, grown by ``margin_m`` along the fingers), where a held object
    is."""
    from simpact.sim import gripper_geometry as gg

    jaw = gg.JAWS[gripper.tool]
    R = geo.quat_to_matrix(np.asarray(gripper.pose.quat_wxyz, float))
    c = np.asarray(gripper.pose.position, float) + R @ np.array([0.0, 0.0, jaw.z_center_m])
    half = np.array([jaw.half_extents_m[0] + margin_m, gripper.width_m / 2, jaw.half_extents_m[2] + margin_m])
    return gg.OrientedBox(c, R, half)


def palm_top_z(gripper: GripperState) -> float:
    """The highest point of the palm box (world z): an arm link reaches above it, an object beside the jaws does
    not."""
    _, hand = _gripper_boxes(gripper)
    b = hand[0]
    return float(b.center_m[2] + np.abs(b.R_world_box[2]) @ b.half_extents_m)


@dataclass(frozen=True, eq=False)
class RobotComponents:
    """Which points above the table (any height, colour ignored) are geometrically connected to the robot: to the
    hand (palm and wrist column, the jaws themselves left out so that an object touching a jaw is not joined to
    the arm) or to the base (a column of ``base_radius_m`` over the robot base, when the observation has one)."""

    arm: np.ndarray  # (N,) bool over the points it was built from
    base: np.ndarray  # (N,) bool


def robot_components(
    P: np.ndarray, h: np.ndarray, gripper: GripperState, robot_base_xy: np.ndarray | None, cfg: SegmenterConfig
) -> RobotComponents:
    """:class:`RobotComponents` of points ``P`` (N, 3) with heights ``h`` (N,) above the table (the self-filtered
    points already removed)."""
    n = len(P)
    up = np.flatnonzero(h > cfg.above_table_m)
    arm, base = np.zeros(n, bool), np.zeros(n, bool)
    if len(up) == 0:
        return RobotComponents(arm, base)
    A = P[up]
    vox_of, comp = _voxel_components(A, cfg.voxel_m, cfg.link_m)
    comp_pt = comp[vox_of]
    _, hand = _gripper_boxes(gripper)
    seed_arm = _in_boxes(A, hand, (cfg.self_filter_margin_m or 0.0) + cfg.link_m)
    arm[up] = np.isin(comp_pt, np.unique(comp_pt[seed_arm]))
    if robot_base_xy is not None:
        seed_base = np.hypot(*(A[:, :2] - robot_base_xy).T) < cfg.robot_base_radius_m
        base[up] = np.isin(comp_pt, np.unique(comp_pt[seed_base]))
    return RobotComponents(arm, base)


def robot_reason(obs: Observation, c: Cluster, linked: tuple[float, float] | None, cfg: SegmenterConfig) -> str:
    """Why cluster ``c`` is the robot, or "" when it may be a task object. Nothing held between the jaws at the
    proprioceptive TCP is the robot. Otherwise, ``"base"``: mostly connected (colour-blind) to the robot base's
    column; ``"arm"``: mostly connected to the hand and reaching above the palm (an arm link; an object touching
    the hand stays below it); ``"unsupported"``: its lowest point is more than ``unsupported_gap_m`` above the surface
    under it and the camera sees through the space below it (a link hanging in the air, not an object whose foot is
    hidden behind something). ``linked`` is the fraction of its points connected to the hand and to the base."""
    box = grip_box(obs.gripper)
    if _in_boxes(c.points_world, [box], 0.0).sum() >= max(5, 0.02 * len(c.points_world)):
        return ""
    if linked is not None:
        arm, base = linked
        if base >= 0.5:
            return "base"
        if arm >= 0.5 and np.percentile(c.points_world[:, 2], 98) > palm_top_z(obs.gripper):
            return "arm"
    gap = c.base_m - c.support_m
    if gap > cfg.unsupported_gap_m:
        h = c.points_world[:, 2]
        low = c.points_world[h <= max(np.percentile(h, 10), np.percentile(h, 2) + 0.005)]
        low = low[:: max(1, len(low) // 300)]
        frac = free_below(obs, low, [d for d in (0.01, 0.02) if d <= gap - 0.005])
        if frac is not None and frac >= 0.6:
            return "unsupported"
    return ""
