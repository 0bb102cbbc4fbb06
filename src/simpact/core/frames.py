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
    def from_plane(cls, normal_world: Sequence[float], offset_m: float, base_pose: Pose | None = None, *,
                   snap_deg: float = 0.5) -> TableFrame:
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
            raise ObservationError("the robot base's x axis (forward) is perpendicular to the table: check the base "
                                   "pose in robot.json (position, quat_wxyz in (w, x, y, z) order)")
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

    def workspace_to_table(self, ws: WorkspaceLimits) -> WorkspaceLimits:
        """The largest table-frame axis-aligned box inside the world-frame box ``ws`` (its corners mapped in,
        shrunk so that the box's image stays inside ``ws``): exact for a frame rotated by a multiple of 90
        degrees, conservative for any other yaw or a tilt."""
        if self.is_identity:
            return ws
        R = self.T_table_world[:3, :3]
        lo_w, hi_w = np.array([ws.x[0], ws.y[0], ws.z[0]]), np.array([ws.x[1], ws.y[1], ws.z[1]])
        c_t = self.point_to_table((lo_w + hi_w) / 2)
        half_w = (hi_w - lo_w) / 2
        # A table box of half extents h maps into the world box iff |R^T| h <= half_w (per world axis). Two
        # candidates, the larger volume wins: all constraints tight (exact for multiples of 90 degrees, best for
        # small tilts), and the rotated box's own extents scaled down uniformly (for yaws near 45 degrees).
        A = np.abs(R.T)
        cands = []
        try:
            h_tight = np.linalg.solve(A, half_w)
            if np.all(np.isfinite(h_tight)) and np.all(h_tight > 0):
                cands.append(h_tight)
        except np.linalg.LinAlgError:
            pass
        h0 = np.abs(R) @ half_w
        cands.append(h0 * min(1.0, float(np.min(half_w / np.maximum(A @ h0, 1e-12)))))
        h = max(cands, key=lambda v: float(np.prod(v)))
        h = h * min(1.0, float(np.min(half_w / np.maximum(A @ h, 1e-12))))  # numerical safety: never outside
        lo, hi = _round(c_t - h, self.decimals), _round(c_t + h, self.decimals)
        return WorkspaceLimits(x=(float(lo[0]), float(hi[0])), y=(float(lo[1]), float(hi[1])),
                               z=(float(lo[2]), float(hi[2])))

    # --- the observation -----------------------------------------------------------------------------------
    def observation_to_table(self, observation: Any) -> Any:
        """The observation in the table frame: camera extrinsics, gripper pose, robot base and workspace."""
        if self.is_identity:
            return observation
        cam = observation.camera
        T_table_cam = _round(self.T_table_world @ cam.T, self.decimals)
        camera = type(cam).from_matrix(cam.intrinsics, T_table_cam, cam.name)
        g = observation.gripper
        gripper = g.model_copy(update={"pose": self.pose_to_table(g.pose)})  # width and tool unchanged
        base = getattr(observation, "robot_base", None)
        return replace(observation, camera=camera, gripper=gripper,
                       workspace=self.workspace_to_table(observation.workspace),
                       robot_base=self.pose_to_table(base) if base is not None else None)

    def to_json(self) -> dict[str, Any]:
        # T exactly (a resumed run must rebuild the very same frame, bit for bit), the rest rounded for reading.
        return {"T_world_table": [[float(v) for v in row] for row in self.T_world_table],
                "tilt_deg": round(self.tilt_deg, 4), "yaw_deg": round(self.yaw_deg, 4),
                "table_origin_world_m": [round(float(v), 6) for v in self.T_world_table[:3, 3]], "source": self.source}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> TableFrame:
        return cls(np.asarray(d["T_world_table"], float), float(d.get("tilt_deg", 0.0)), str(d.get("source", "")))


def _round(a, decimals: int | None) -> np.ndarray:
    return np.asarray(a, float) if decimals is None else np.round(np.asarray(a, float), decimals)


def _rounded(pose: Pose, decimals: int | None) -> Pose:
    if decimals is None:
        return pose
    q = _round(pose.quat_wxyz, decimals)
    return Pose(position=tuple(float(v) for v in _round(pose.position, decimals)), quat_wxyz=tuple(float(v) for v in q))
