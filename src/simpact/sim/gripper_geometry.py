"""The parallel-jaw gripper's geometry, shared by every simulator so that all of them see the same tool.

Gripper frame (the TCP): origin between the fingertips; +z is the approach direction (from the palm toward
the fingertips; with ``DOWNWARD_QUAT_WXYZ`` it points down the world z axis); +y is the opening direction;
+x completes a right-handed frame. Dimensions follow the Franka hand; the fully open width is 0.1 m as in
the paper. The "paddle" tool has wide flat jaws for squeezing dough (the paper's 3D-printed end effector).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from simpact.core import geometry as geo

Tool = Literal["fingers", "paddle"]


@dataclass(frozen=True)
class JawDims:
    half_extents_m: tuple[float, float, float]  # finger box half sizes in the gripper frame (x, y, z)
    z_center_m: float  # finger box centre along gripper z (TCP at 0; negative = toward the palm)


JAWS: dict[str, JawDims] = {
    # 2 cm wide, 1.2 cm thick, 5 cm long fingers; tips reach 1 cm beyond the TCP.
    "fingers": JawDims(half_extents_m=(0.01, 0.006, 0.025), z_center_m=-0.015),
    # 8 cm wide, 0.8 cm thick, 6 cm tall flat plates.
    "paddle": JawDims(half_extents_m=(0.04, 0.004, 0.03), z_center_m=-0.02),
}
PALM_HALF_EXTENTS_M = (0.03, 0.1, 0.03)
PALM_Z_CENTER_M = -0.07  # palm box centre along gripper z
HAND_MASS_KG = 0.73
FINGER_MASS_KG = 0.015


@dataclass(frozen=True)
class OrientedBox:
    center_m: np.ndarray  # (3,) world frame
    R_world_box: np.ndarray  # (3, 3)
    half_extents_m: np.ndarray  # (3,)


def finger_boxes(tcp_pos_m, tcp_quat_wxyz, width_m: float, tool: Tool = "fingers") -> list[OrientedBox]:
    """World-frame boxes of the two jaws for a TCP pose and opening width (inner faces ``width_m`` apart)."""
    jaw = JAWS[tool]
    R = geo.quat_to_matrix(np.asarray(tcp_quat_wxyz, float))
    p = np.asarray(tcp_pos_m, float)
    hy = jaw.half_extents_m[1]
    out = []
    for side in (+1.0, -1.0):
        c_local = np.array([0.0, side * (width_m / 2 + hy), jaw.z_center_m])
        out.append(OrientedBox(center_m=p + R @ c_local, R_world_box=R, half_extents_m=np.array(jaw.half_extents_m)))
    return out


def box_sdf(points_m: np.ndarray, box: OrientedBox) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance (N,) from points (N, 3) to an oriented box, and the outward unit normal (N, 3) in world."""
    local = (np.asarray(points_m, float) - box.center_m) @ box.R_world_box
    q = np.abs(local) - box.half_extents_m
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
    inside = np.minimum(q.max(axis=1), 0.0)
    d = outside + inside
    # Normal: gradient of the SDF, taken per point from the outside part or the dominant face.
    g = np.where(q > 0, q, 0.0) * np.sign(local)
    no_out = outside < 1e-12
    if np.any(no_out):
        axis = np.argmax(q[no_out], axis=1)
        gi = np.zeros((no_out.sum(), 3))
        gi[np.arange(len(axis)), axis] = np.sign(local[no_out][np.arange(len(axis)), axis])
        g[no_out] = gi
    n = g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-12)
    return d, n @ box.R_world_box.T
