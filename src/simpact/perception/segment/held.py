"""An object held between the jaws: which points lie between them (in the TCP frame of the proprioceptive pose and
width, ``sim.gripper_geometry``'s frame: +y opens the jaws, +z points from the palm to the fingertips), whether the
gripper holds something there, and when a cluster hangs from the jaws rather than resting on a surface.

The self-filter grows every gripper box by a margin against depth noise; grown into the gap between the jaws it
would eat a held object's sides (a 4 cm cube held by 4 cm jaws kept 2 cm of its width). When something is held,
the points between the inner faces are the object's: only the fingers' own boxes are theirs there.
"""

from __future__ import annotations

import numpy as np

from simpact.core import geometry as geo
from simpact.core.observation import Observation
from simpact.core.types import GripperState
from simpact.perception.segment.plane import Plane

HOLD_MIN_WIDTH_M = 0.003  # a gripper closed on nothing reads about zero
INNER_FACE_M = 0.001  # points closer than this to an inner face are the face's own
HOLD_MIN_POINTS = 5  # points in the middle half of the gap that make it hold something
HANG_M = 0.01  # a cluster between the jaws this far above the surface under it hangs from them


def tcp_coordinates(points_world: np.ndarray, gripper: GripperState) -> np.ndarray:
    """Points (N, 3), world metres, in the TCP frame of the proprioceptive pose."""
    R = geo.quat_to_matrix(np.asarray(gripper.pose.quat_wxyz, float))
    D = np.asarray(points_world, float) - np.asarray(gripper.pose.position, float)
    # one axis at a time: (N, 3) @ (3, 3) is slow in numpy for a whole image's points
    return np.column_stack([np.einsum("ij,j->i", D, R[:, k]) for k in range(3)])


def _jaw_span(gripper: GripperState) -> tuple[float, float, float]:
    """The jaws' half width along x and the z range in the TCP frame between the palm's underside (a paddle's plates
    reach up beside the palm) and the fingertips."""
    from simpact.sim import gripper_geometry as gg

    jaw = gg.JAWS[gripper.tool]
    hx, _, hz = jaw.half_extents_m
    palm_bottom = gg.PALM_Z_CENTER_M + gg.PALM_HALF_EXTENTS_M[2]
    return hx, max(jaw.z_center_m - hz, palm_bottom), jaw.z_center_m + hz


def between_jaws(
    points_world: np.ndarray, gripper: GripperState, inner_fraction: float = 1.0, inset_m: float = 0.0
) -> np.ndarray:
    """Which points (N,) lie between the jaws' inner faces, within the fingers' span along x and z (less ``inset_m``
    at the palm's and the fingertips' ends), and, with ``inner_fraction`` < 1, within that fraction of the gap
    around its middle plane."""
    L = tcp_coordinates(points_world, gripper)
    hx, z0, z1 = _jaw_span(gripper)
    half_gap = gripper.width_m / 2 - INNER_FACE_M
    return (
        (np.abs(L[:, 1]) < inner_fraction * half_gap)
        & (np.abs(L[:, 0]) <= hx)
        & (L[:, 2] >= z0 + inset_m)
        & (L[:, 2] <= z1 - inset_m)
    )


def gap_slab(points_world: np.ndarray, gripper: GripperState) -> np.ndarray:
    """Which points (N,) lie between the planes of the jaws' inner faces (up to ``INNER_FACE_M`` beyond them: a held
    object's sides touch the faces) and on the fingertips' side of the palm: where a held object may be, whatever
    it reaches beyond the fingers along x or below their tips."""
    from simpact.sim import gripper_geometry as gg

    L = tcp_coordinates(points_world, gripper)
    palm_bottom = gg.PALM_Z_CENTER_M + gg.PALM_HALF_EXTENTS_M[2]
    return (np.abs(L[:, 1]) < gripper.width_m / 2 + INNER_FACE_M) & (L[:, 2] > palm_bottom)


def holds_something(points_world: np.ndarray, gripper: GripperState, inset_m: float = 0.005) -> bool:
    """Whether the gripper holds something: its jaws are apart and points (N, 3), world metres, fill the middle
    half of the gap between them, ``inset_m`` clear of the palm and of the fingertips (an empty gripper's inner
    faces seen with depth noise stay near the faces, its palm's underside above the gap, a table below the tips)."""
    if gripper.width_m <= HOLD_MIN_WIDTH_M:
        return False
    P = np.asarray(points_world, float)
    near = np.sum((P - np.asarray(gripper.pose.position, float)) ** 2, axis=1) < 0.1**2  # the jaws reach 5 cm
    return int(between_jaws(P[near], gripper, 0.5, inset_m).sum()) >= HOLD_MIN_POINTS


def hangs_from_jaws(points_world: np.ndarray, gripper: GripperState, base_m: float, support_m: float) -> bool:
    """Whether a cluster (points (N, 3), world metres) hangs from the jaws: enough of it lies between them
    (``HOLD_MIN_POINTS``, or 2 % of a large one) and its lowest point ``base_m`` is at least ``HANG_M`` above the
    surface found under it (``support_m``; heights above the table), so that an object resting on the table between
    open jaws still stands on the table."""
    if gripper.width_m <= HOLD_MIN_WIDTH_M or base_m - support_m < HANG_M:
        return False
    inside = int(between_jaws(points_world, gripper).sum())
    return inside >= max(HOLD_MIN_POINTS, 0.02 * len(points_world))


def held_base(
    observation: Observation, plane: Plane, mask: np.ndarray, support_m: float, above_m: float
) -> float | None:
    """The lowest height above the table (m) of a segment (an image mask (H, W), any segmenter's) that hangs from the
    jaws (:func:`hangs_from_jaws`, over the surface ``support_m`` found under it), or None for one that does not.
    Only its points higher than ``above_m`` count, as for the tabletop clusters."""
    if observation.gripper.width_m <= HOLD_MIN_WIDTH_M:
        return None
    P = observation.points_world().reshape(-1, 3)[np.asarray(mask, bool).ravel()]
    P = P[np.isfinite(P[:, 2])]
    h = plane.height(P)
    P, h = P[h > above_m], h[h > above_m]
    if len(h) == 0:
        return None
    base = float(np.percentile(h, 2))
    return base if hangs_from_jaws(P, observation.gripper, base, support_m) else None
