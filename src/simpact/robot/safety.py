"""The safety layer between a plan and a real arm: every waypoint passes it before any motion is sent.

``check_plan(start, waypoints, limits)`` takes the measured TCP pose and the planned waypoints (world frame,
metres, seconds) and returns a :class:`SafePlan` only if *every* segment passes; otherwise it raises
:class:`SafetyViolation` naming the first waypoint and the limit it breaks, and nothing moves. What it checks,
per segment (the first one starts at the measured TCP):

- the target inside the workspace box, and not below the floor: the table height plus a margin;
- the step between consecutive targets at most ``max_step_m``;
- speed and acceleration: a rest-to-rest move of distance d at most ``max_speed_m_s`` and ``max_accel_m_s2``
  needs at least ``t_min(d) = d / v + v / a`` (or ``2 sqrt(d / a)`` for a short move that never reaches v); a
  waypoint whose ``duration_s`` is shorter asks for more than the limits and is refused. The same for the
  rotation (angle, ``max_angular_speed_rad_s``, ``max_angular_accel_rad_s2``).

The arm's own trajectory generator is also capped at these speeds and accelerations (franky's dynamics
limits), so a plan that passes is executed within them. What it does not check: collisions of the arm's
links with the scene, forces, joint limits and reachability (the robot's own reflexes and controller refuse
those, and the world records the error as a fault).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from pydantic import Field, model_validator

from simpact.core import geometry as geo
from simpact.core.types import GRIPPER_MAX_WIDTH_M, Frozen, Pose, Waypoint, WorkspaceLimits
from simpact.errors import SimpactError


class SafetyViolation(SimpactError, ValueError):
    """A waypoint breaks a safety limit; ``index`` is its position in the plan (0-based; messages count from
    1), ``limit`` the rule."""

    def __init__(self, message: str, *, index: int, limit: str):
        super().__init__(message)
        self.index, self.limit = index, limit


class SafetyLimits(Frozen):
    """The limits every waypoint must satisfy (world frame = the robot base frame; metres, seconds, radians)."""

    workspace: WorkspaceLimits = WorkspaceLimits(x=(0.25, 0.75), y=(-0.35, 0.35), z=(0.0, 0.5))
    table_z_m: float = 0.0  # the table top's height in the world frame
    table_margin_m: float = Field(0.01, ge=0.0)  # the TCP stays this far above the table top
    # The defaults pass every waypoint the planner times at its own limits (simpact.actions.action2pose's
    # MotionLimits: 0.12 m/s, 0.8 rad/s, at least 0.3 s) and stay far below the arm's (FR3: 3 m/s, 9 m/s^2).
    max_speed_m_s: float = Field(0.25, gt=0.0)
    max_accel_m_s2: float = Field(2.0, gt=0.0)
    max_angular_speed_rad_s: float = Field(1.2, gt=0.0)
    max_angular_accel_rad_s2: float = Field(12.0, gt=0.0)
    max_step_m: float = Field(0.3, gt=0.0)
    gripper_max_width_m: float = Field(0.08, gt=0.0, le=GRIPPER_MAX_WIDTH_M)  # the hand's stroke (Franka Hand: 8 cm)

    @model_validator(mode="after")
    def _floor_inside(self) -> SafetyLimits:
        if self.floor_m >= self.workspace.z[1]:
            raise ValueError(
                f"the floor (table {self.table_z_m} m + margin {self.table_margin_m} m) is at or above "
                f"the workspace top z_max={self.workspace.z[1]} m: raise workspace.z or lower the table"
            )
        return self

    @property
    def floor_m(self) -> float:
        """The lowest TCP height allowed: the table top plus the margin (or the workspace's z_min if higher)."""
        return max(self.table_z_m + self.table_margin_m, self.workspace.z[0])

    def effective_workspace(self) -> WorkspaceLimits:
        """The box the TCP may visit: the workspace with its bottom raised to the floor."""
        ws = self.workspace
        return WorkspaceLimits(x=ws.x, y=ws.y, z=(self.floor_m, ws.z[1]))


def min_rest_to_rest_time(distance: float, v_max: float, a_max: float) -> float:
    """The shortest time to cover ``distance`` from rest to rest with speed at most v_max and acceleration at
    most a_max (a trapezoidal profile; a triangular one when the move is too short to reach v_max)."""
    if distance <= 0.0:
        return 0.0
    if distance >= v_max * v_max / a_max:
        return distance / v_max + v_max / a_max
    return 2.0 * math.sqrt(distance / a_max)


@dataclass(frozen=True)
class Segment:
    """One checked motion: from ``start`` to the waypoint's TCP pose, the hand's width, the time allowed."""

    index: int
    start: Pose
    target: Pose
    width_m: float  # the commanded width, capped at the hand's stroke
    duration_s: float
    distance_m: float
    angle_rad: float
    t_min_s: float  # the shortest time the limits allow for this segment

    @property
    def mean_speed_m_s(self) -> float:
        return self.distance_m / self.duration_s


@dataclass(frozen=True)
class SafePlan:
    """Waypoints that passed every check, as segments; only ``check_plan`` makes one."""

    segments: tuple[Segment, ...]
    limits: SafetyLimits
    start: Pose
    _token: object = None

    def __post_init__(self) -> None:
        if self._token is not _TOKEN:
            raise SafetyViolation(
                "a SafePlan comes only from check_plan(); build it from the waypoints", index=-1, limit="unchecked"
            )


_TOKEN = object()
_TIME_SLACK = 1e-6  # seconds: rounding in the durations of a plan written to JSON


def check_plan(start: Pose, waypoints: Sequence[Waypoint], limits: SafetyLimits) -> SafePlan:
    """Every waypoint against every limit; a :class:`SafePlan` if all pass, else :class:`SafetyViolation`."""
    if not waypoints:
        return SafePlan((), limits, start, _token=_TOKEN)
    ws, floor = limits.workspace, limits.floor_m
    segments: list[Segment] = []
    prev = start
    for i, w in enumerate(waypoints):
        if not isinstance(w, Waypoint):
            raise SafetyViolation(f"waypoint {i + 1} is a {type(w).__name__}, not a Waypoint", index=i, limit="type")
        p = w.pose.p
        if (bad := ws.violation(p)) is not None:
            raise SafetyViolation(f"waypoint {i + 1}: {bad}", index=i, limit="workspace")
        if p[2] < floor - 1e-9:
            raise SafetyViolation(
                f"waypoint {i + 1}: z={p[2]:.3f} m is below the floor {floor:.3f} m (table "
                f"{limits.table_z_m:.3f} m + margin {limits.table_margin_m:.3f} m)",
                index=i,
                limit="floor",
            )
        d = float(np.linalg.norm(p - prev.p))
        if d > limits.max_step_m + 1e-9:
            raise SafetyViolation(
                f"waypoint {i + 1}: a step of {d:.3f} m from the previous pose exceeds max_step_m="
                f"{limits.max_step_m:.3f} m; add intermediate waypoints",
                index=i,
                limit="step",
            )
        ang = float(geo.quat_angle(prev.q, w.pose.q))
        t_lin = min_rest_to_rest_time(d, limits.max_speed_m_s, limits.max_accel_m_s2)
        t_rot = min_rest_to_rest_time(ang, limits.max_angular_speed_rad_s, limits.max_angular_accel_rad_s2)
        if w.duration_s + _TIME_SLACK < t_lin:
            raise SafetyViolation(
                f"waypoint {i + 1}: {d:.3f} m in {w.duration_s:.3f} s needs at least {t_lin:.3f} s within "
                f"max_speed_m_s={limits.max_speed_m_s} and max_accel_m_s2={limits.max_accel_m_s2}; give it a longer "
                "duration",
                index=i,
                limit="speed",
            )
        if w.duration_s + _TIME_SLACK < t_rot:
            raise SafetyViolation(
                f"waypoint {i + 1}: a {math.degrees(ang):.1f} deg turn in {w.duration_s:.3f} s needs at least "
                f"{t_rot:.3f} s within max_angular_speed_rad_s={limits.max_angular_speed_rad_s} and "
                f"max_angular_accel_rad_s2={limits.max_angular_accel_rad_s2}",
                index=i,
                limit="angular_speed",
            )
        segments.append(
            Segment(
                index=i,
                start=prev,
                target=w.pose,
                width_m=min(w.gripper_width_m, limits.gripper_max_width_m),
                duration_s=w.duration_s,
                distance_m=d,
                angle_rad=ang,
                t_min_s=max(t_lin, t_rot),
            )
        )
        prev = w.pose
    return SafePlan(tuple(segments), limits, start, _token=_TOKEN)


# --- the dry run: what would be sent, as text -------------------------------------------------------------------
def describe_plan(plan: SafePlan, host: str, *, columns: int = 41, rows: int = 21) -> str:
    """The dry run's printout: one line per motion and a top-down picture of the path in the workspace.

    The picture looks down the world z axis with the robot's forward (+x) up the page and +y (left) to the
    left: ``R`` the robot base (the world origin) when it is in view, ``S`` the start, ``1``-``9`` then
    ``a``-``z`` the waypoints, ``.`` the straight path between them, ``#`` the workspace's edge.
    """
    ws = plan.limits.workspace
    lines = [
        f"DRY RUN: nothing was sent to the robot at {host}. {len(plan.segments)} motion(s) passed the safety layer:",
        "   #      x       y       z   width  duration  distance  t_min",
        f"start {_xyz(plan.start)}",
    ]
    for s in plan.segments:
        lines.append(
            f"{s.index + 1:4d} {_xyz(s.target)}  {s.width_m:.3f}  {s.duration_s:7.2f}s  {s.distance_m:7.3f}m"
            f"  {s.t_min_s:5.2f}s"
        )
    lines.append(
        f"top-down (x forward = up, y left = left), workspace x {ws.x[0]:.2f}..{ws.x[1]:.2f} m, "
        f"y {ws.y[0]:.2f}..{ws.y[1]:.2f} m, floor z = {plan.limits.floor_m:.3f} m:"
    )
    lines += _top_down(plan, columns, rows)
    return "\n".join(lines)


def _xyz(p: Pose) -> str:
    x, y, z = p.position
    return f"{x:+.3f} {y:+.3f} {z:+.3f}"


def _top_down(plan: SafePlan, columns: int, rows: int) -> list[str]:
    ws = plan.limits.workspace
    grid = [[" "] * columns for _ in range(rows)]

    def cell(x: float, y: float) -> tuple[int, int] | None:
        r = round((ws.x[1] - x) / (ws.x[1] - ws.x[0]) * (rows - 1))
        c = round((ws.y[1] - y) / (ws.y[1] - ws.y[0]) * (columns - 1))
        return (r, c) if 0 <= r < rows and 0 <= c < columns else None

    pts = [plan.start.position] + [s.target.position for s in plan.segments]
    for a, b in zip(pts[:-1], pts[1:]):
        for t in np.linspace(0.0, 1.0, 4 * (columns + rows)):
            rc = cell(a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]))
            if rc is not None:
                grid[rc[0]][rc[1]] = "."
    labels = "123456789abcdefghijklmnopqrstuvwxyz"
    for i, p in reversed(list(enumerate(pts[1:]))):  # where waypoints share a cell, the earliest shows
        if (rc := cell(p[0], p[1])) is not None:
            grid[rc[0]][rc[1]] = labels[i] if i < len(labels) else "+"
    if (rc := cell(plan.start.position[0], plan.start.position[1])) is not None:
        grid[rc[0]][rc[1]] = "S"
    if (rc := cell(0.0, 0.0)) is not None:
        grid[rc[0]][rc[1]] = "R"
    edge = "#" * (columns + 2)
    return [edge] + ["#" + "".join(r) + "#" for r in grid] + [edge]
