"""Where the table is hidden from the camera: does a rope's visible end run on out of sight?

A rope whose free end lies behind something nearer the camera (the gripper hovering at its start pose, a tall
object) is seen shorter than it is, and its visible end is not its end. One image cannot say how much of it is
hidden: the table behind a hovering hand is hidden over 8 to 40 cm, and the hidden part of the rope can be any
part of that. So perception does not guess a length; it reports that the end runs out of sight, and how much
table is hidden there, so the planner (and the user: observe with the arm clear of the view) know.

A table point is hidden when the depth seen at its pixel is nearer the camera than the point by more than
``margin_m`` (something in front of it) or missing. The walk starts at the visible end and follows the end's
tangent on the table (planning frame, z up, metres).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from simpact.core.observation import Observation


@dataclass(frozen=True)
class HiddenRun:
    """The table hidden from the camera beyond a point, along a direction (metres, planning frame)."""

    starts_after_m: float  # visible table between the point and the first hidden sample
    length_m: float  # the hidden stretch's length along the direction (at most the walk's reach)
    out_of_view: bool  # the walk left the image before the table was seen again

    @property
    def hidden(self) -> bool:
        return self.length_m > 0.0


def hidden_run(
    point_m: np.ndarray,
    direction_xy: np.ndarray,
    observation: Observation,
    *,
    step_m: float = 0.005,
    reach_m: float = 0.4,
    margin_m: float = 0.015,
    gap_m: float = 0.025,
    min_length_m: float = 0.02,
) -> HiddenRun:
    """The hidden table that starts within ``gap_m`` of ``point_m`` (a visible rope end: its centreline stops
    about a radius short of the occluder's edge) along ``direction_xy``, up to ``reach_m``; a stretch shorter
    than ``min_length_m`` (depth noise at a silhouette) is no hidden run. ``observation`` is in the same frame
    as the point."""
    d = np.asarray(direction_xy, float)[:2]
    n = float(np.linalg.norm(d))
    if n < 1e-9:
        return HiddenRun(0.0, 0.0, False)
    d = d / n
    cam = observation.camera
    T_cam_world = np.linalg.inv(cam.T)
    K, D = cam.intrinsics, observation.depth_m
    steps = int(reach_m / step_m)
    s = step_m * np.arange(1, steps + 1)
    P = np.repeat(np.asarray(point_m, float)[None, :3], steps, axis=0)
    P[:, :2] += s[:, None] * d
    Pc = P @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
    ahead = Pc[:, 2] > 1e-6
    uv = np.full((steps, 2), -1.0)
    uv[ahead] = K.project(Pc[ahead])
    inside = ahead & (uv[:, 0] >= 0) & (uv[:, 0] < K.width) & (uv[:, 1] >= 0) & (uv[:, 1] < K.height)
    state: list[bool | None] = []  # True hidden, False seen, None out of view (the walk stops there)
    for k in range(steps):
        if not inside[k]:
            state.append(None)
            break
        z = float(D[int(uv[k, 1]), int(uv[k, 0])])
        state.append(bool(not np.isfinite(z) or z <= 0 or z < Pc[k, 2] - margin_m))
    first = next((k for k, h in enumerate(state) if h), None)
    if first is None or s[first] > gap_m:
        return HiddenRun(0.0, 0.0, False)
    k = first
    while k < len(state) and state[k]:
        k += 1
    length = float(s[k - 1] - s[first] + step_m)
    if length < min_length_m:
        return HiddenRun(0.0, 0.0, False)
    return HiddenRun(float(s[first] - step_m), length, k < len(state) and state[k] is None)
