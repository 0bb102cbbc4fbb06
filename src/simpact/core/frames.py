"""The planning frame: where a user's world frame meets the table that simpact plans on.

simpact accepts any right-handed, z-up world frame (a robot's base frame with the table top at z = 0.8 m, a
benchmark's frame rotated about z, a lab frame). It plans in one frame, the *table frame*:

- z is the table's upward normal and the table top is z = 0 (what the prompts, the simulators and the offline
  stand-in assume);
- x is the robot's forward direction (the x axis of the robot base pose in ``robot.json``, projected onto the
  table); without a base pose, world +x is taken as forward;
- the origin is the robot base projected onto the table (the world origin projected, without a base pose).

``TableFrame.observation_to_table`` moves an observation into that frame (camera extrinsics, gripper pose,
robot base, workspace); planning, simulation, the VLM's context, rollouts and run directories are all in it;
``waypoints_to_world`` maps the planned waypoints back to the world frame for execution. In a world whose
frame already is a table frame (the lab) the transform is the identity, exactly.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from simpact.core import geometry as geo
from simpact.core.types import Pose, Waypoint, WorkspaceLimits
from simpact.errors import ObservationError

# Quantities are rounded to this many decimals (a nanometre, a nano-radian) when they cross the frame boundary, so
# that the planning-frame observation, and so the whole plan, is the same bits whichever world frame it came
# from: float noise of a frame's choice would otherwise flip voxel boundaries in perception.
DECIMALS = 9


@dataclass(frozen=True, eq=False)
class TableFrame:
    """``T_world_table`` (4, 4): table frame to world frame. ``tilt_deg`` is the table normal's angle from world
    +z (a calibration error when it is not 0), ``table_height_m`` the table top's world z below the origin."""

    T_world_table: np.ndarray
    tilt_deg: float = 0.0
    source: str = "identity"
    decimals: int | None = DECIMALS  # rounding at the boundary (None: exact, for a test harness moving a world)

    @classmethod
    def identity(cls) -> TableFrame:
        return cls(np.eye(4), 0.0, "identity")

    @classmethod
    def from_plane(
        cls,
        normal_world: Sequence[float] | np.ndarray,
        offset_m: float,
        base_pose: Pose | None = None,
        *,
        snap_deg: float = 0.5,
    ) -> TableFrame:
        """The table frame of the plane ``normal . x = offset`` (world frame, unit normal pointing up), with x
        along the robot base's forward (world +x without a base pose). A normal within ``snap_deg`` of world
        +z is taken as exactly vertical: the observation format's world frame is z-up, and depth noise should
        not tilt a level table."""
        n = np.asarray(normal_world, float)
        n = n / np.linalg.norm(n)
        if n[2] < 0:
            n, offset_m = -n, -offset_m
        tilt = math.degrees(math.acos(float(np.clip(n[2], -1.0, 1.0))))
        if base_pose is not None:
            origin_w = np.asarray(base_pose.position, float)
            fwd = geo.quat_to_matrix(np.asarray(base_pose.quat_wxyz, float))[:, 0]
        else:
            origin_w, fwd = np.zeros(3), np.array([1.0, 0.0, 0.0])
        if tilt <= snap_deg:
            # Level: the plane's height under the frame's origin (the robot base), a physical point, so that the
            # same table gives the same frame whatever world frame it is described in.
            offset_m = float((offset_m - n[0] * origin_w[0] - n[1] * origin_w[1]) / n[2])
            n, tilt = np.array([0.0, 0.0, 1.0]), 0.0
        x = fwd - (fwd @ n) * n
        if np.linalg.norm(x) < 1e-6:
            raise ObservationError(
                "the robot base's x axis (forward) is perpendicular to the table: check the base "
                "pose in robot.json (position, quat_wxyz in (w, x, y, z) order)"
            )
        x = x / np.linalg.norm(x)
        y = np.cross(n, x)
        origin = origin_w - (origin_w @ n - offset_m) * n  # projected onto the plane
        T = np.eye(4)
        T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, n, origin
        src = "table plane" + (" and robot base" if base_pose is not None else " and world +x as forward")
        return cls(T, tilt, src)

    @property
    def T_table_world(self) -> np.ndarray:
        return geo.invert_transform(self.T_world_table)

    @property
    def is_identity(self) -> bool:
        return bool(np.allclose(self.T_world_table, np.eye(4), atol=1e-12))

    @property
    def yaw_deg(self) -> float:
        """The table frame's x axis heading in the world (degrees about world z)."""
        return math.degrees(math.atan2(self.T_world_table[1, 0], self.T_world_table[0, 0]))

    # --- points, poses, waypoints ------------------------------------------------------------------------
    def point_to_table(self, p_world) -> np.ndarray:
        return geo.transform_points(self.T_table_world, np.asarray(p_world, float))

    def point_to_world(self, p_table) -> np.ndarray:
        return geo.transform_points(self.T_world_table, np.asarray(p_table, float))

    def pose_to_table(self, pose: Pose) -> Pose:
        return _rounded(Pose.from_matrix(self.T_table_world @ pose.as_matrix()), self.decimals)

    def pose_to_world(self, pose: Pose) -> Pose:
        return _rounded(Pose.from_matrix(self.T_world_table @ pose.as_matrix()), self.decimals)

    def waypoints_to_world(self, waypoints: Sequence[Waypoint]) -> tuple[Waypoint, ...]:
        """Planned (table-frame) waypoints as the world executes them; widths and durations unchanged."""
        if self.is_identity:
            return tuple(waypoints)
        return tuple(w.model_copy(update={"pose": self.pose_to_world(w.pose)}) for w in waypoints)

    def waypoints_to_table(self, waypoints: Sequence[Waypoint]) -> tuple[Waypoint, ...]:
        if self.is_identity:
            return tuple(waypoints)
        return tuple(w.model_copy(update={"pose": self.pose_to_table(w.pose)}) for w in waypoints)

    def workspace_to_table(self, ws: WorkspaceLimits, *, exact: bool = False) -> WorkspaceLimits:
        """The world-frame workspace ``ws`` in the table frame.

        ``exact``: the same box, its frame mapped (a frame move: nothing is lost). Otherwise the planning box: the
        largest table-frame axis-aligned box inside ``ws``, what the planner and its prompts reason in. It is
        exact when the box's axes are the table's up to a multiple of 90 degrees; for any other yaw the height
        range is kept exactly and the footprint is the largest rectangle inside the turned one; a tilt shrinks
        all three (conservative: the box's image never leaves ``ws``)."""
        if self.is_identity:
            return ws
        T_table_box = self.T_table_world @ (ws.frame.as_matrix() if ws.frame is not None else np.eye(4))
        if exact:
            return _box_in(ws, T_table_box, self.decimals)
        R = T_table_box[:3, :3]
        lo_b, hi_b = np.array([ws.x[0], ws.y[0], ws.z[0]]), np.array([ws.x[1], ws.y[1], ws.z[1]])
        c_t = geo.transform_points(T_table_box, (lo_b + hi_b) / 2)
        half_b = (hi_b - lo_b) / 2
        if abs(abs(R[2, 2]) - 1.0) < 1e-9:  # turned about z only: the heights map exactly
            hx, hy = inscribed_rectangle(half_b[0], half_b[1], math.atan2(R[1, 0], R[0, 0]))
            h = np.array([hx, hy, half_b[2]])
        else:
            h = _inscribed_box(np.abs(R.T), half_b)
        lo, hi = _round(c_t - h, self.decimals), _round(c_t + h, self.decimals)
        return WorkspaceLimits(
            x=(float(lo[0]), float(hi[0])), y=(float(lo[1]), float(hi[1])), z=(float(lo[2]), float(hi[2]))
        )

    # --- the observation -----------------------------------------------------------------------------------
    def observation_to_table(self, observation: Any, *, exact_workspace: bool = False) -> Any:
        """The observation in the table frame: camera extrinsics, gripper pose, robot base and workspace (the
        planning box inside it, or the very box with ``exact_workspace``)."""
        if self.is_identity:
            return observation
        cam = observation.camera
        T_table_cam = _round(self.T_table_world @ cam.T, self.decimals)
        camera = type(cam).from_matrix(cam.intrinsics, T_table_cam, cam.name)
        g = observation.gripper
        gripper = g.model_copy(update={"pose": self.pose_to_table(g.pose)})  # width and tool unchanged
        base = getattr(observation, "robot_base", None)
        return replace(
            observation,
            camera=camera,
            gripper=gripper,
            workspace=self.workspace_to_table(observation.workspace, exact=exact_workspace),
            robot_base=self.pose_to_table(base) if base is not None else None,
        )

    def to_json(self) -> dict[str, Any]:
        # T exactly (a resumed run must rebuild the very same frame, bit for bit), the rest rounded for reading.
        return {
            "T_world_table": [[float(v) for v in row] for row in self.T_world_table],
            "tilt_deg": round(self.tilt_deg, 4),
            "yaw_deg": round(self.yaw_deg, 4),
            "table_origin_world_m": [round(float(v), 6) for v in self.T_world_table[:3, 3]],
            "source": self.source,
        }

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> TableFrame:
        return cls(np.asarray(d["T_world_table"], float), float(d.get("tilt_deg", 0.0)), str(d.get("source", "")))


def inscribed_rectangle(a: float, b: float, yaw_rad: float) -> tuple[float, float]:
    """Half extents ``(hx, hy)`` of the largest axis-aligned rectangle centred in a rectangle of half extents
    ``(a, b)`` turned by ``yaw_rad``: the largest product hx * hy with every corner inside, i.e. with
    hx |cos| + hy |sin| <= a and hx |sin| + hy |cos| <= b."""
    c, s = abs(math.cos(yaw_rad)), abs(math.sin(yaw_rad))
    if s < 1e-12:
        return a, b
    if c < 1e-12:
        return b, a
    cands = [(a / (2 * c), a / (2 * s)), (b / (2 * s), b / (2 * c))]  # one constraint tight, at its best product
    det = c * c - s * s
    if abs(det) > 1e-12:  # both tight
        cands.append(((a * c - b * s) / det, (b * c - a * s) / det))
    ok = [
        (hx, hy)
        for hx, hy in cands
        if hx > 0 and hy > 0 and hx * c + hy * s <= a * (1 + 1e-12) and hx * s + hy * c <= b * (1 + 1e-12)
    ]
    return max(ok, key=lambda h: h[0] * h[1])


def _inscribed_box(A: np.ndarray, half_b: np.ndarray) -> np.ndarray:
    """Half extents of a large axis-aligned box whose image lies in the box of half extents ``half_b``, where
    ``A = |R_box_table|``: a table box of half extents h maps inside iff A h <= half_b. Two candidates, the larger
    volume wins: all constraints tight (best for small tilts), and the box's own extents scaled down uniformly."""
    cands = []
    try:
        h_tight = np.linalg.solve(A, half_b)
        if np.all(np.isfinite(h_tight)) and np.all(h_tight > 0):
            cands.append(h_tight)
    except np.linalg.LinAlgError:
        pass
    h0 = A.T @ half_b
    cands.append(h0 * min(1.0, float(np.min(half_b / np.maximum(A @ h0, 1e-12)))))
    h = max(cands, key=lambda v: float(np.prod(v)))
    return h * min(1.0, float(np.min(half_b / np.maximum(A @ h, 1e-12))))  # numerical safety: never outside


def _box_in(ws: WorkspaceLimits, T_new_box: np.ndarray, decimals: int | None) -> WorkspaceLimits:
    """``ws`` described in another frame, where its own frame is ``T_new_box``: the same box. A frame whose axes
    are the new frame's keeps the box axis-aligned (its ranges shifted)."""
    R, t = T_new_box[:3, :3], T_new_box[:3, 3]
    if np.allclose(R, np.eye(3), atol=1e-12):
        lo, hi = (
            _round(np.array([ws.x[0], ws.y[0], ws.z[0]]) + t, decimals),
            _round(np.array([ws.x[1], ws.y[1], ws.z[1]]) + t, decimals),
        )
        return WorkspaceLimits(
            x=(float(lo[0]), float(hi[0])), y=(float(lo[1]), float(hi[1])), z=(float(lo[2]), float(hi[2]))
        )
    return ws.model_copy(update={"frame": _rounded(Pose.from_matrix(T_new_box), decimals)})


def _round(a, decimals: int | None) -> np.ndarray:
    return np.asarray(a, float) if decimals is None else np.round(np.asarray(a, float), decimals)


def _rounded(pose: Pose, decimals: int | None) -> Pose:
    if decimals is None:
        return pose
    q = _round(pose.quat_wxyz, decimals)
    return Pose(position=tuple(float(v) for v in _round(pose.position, decimals)), quat_wxyz=tuple(float(v) for v in q))
