"""Avoid obstacle: "Push the orange bottle around the box to the image's bottom-right."

An orange bottle (cylinder, 6-7 cm diameter, 15-20 cm tall, 0.2-0.5 kg, table friction 0.3-0.45) stands in the
part of the table that the tripod image shows top-left. "The image's bottom-right" is defined from the tripod
camera itself: the target region is the set of table points that project into the bottom-right quadrant of
the 640x480 image, inset by 40 px from the image centre lines and 20 px from the image border (u in [360, 620],
v in [280, 460]; on the table this is a trapezoid roughly 30 cm deep and 25-40 cm wide, its near corner about
5 cm right of and 5 cm toward the camera from the image centre's table point). A heavy box (8-12 cm sides,
8-14 cm tall, 0.6-1.5 kg) stands halfway between the bottle and the table point under the quadrant's centre
pixel (480, 360), so a straight push runs the bottle into it.

Success, measured after execution and settling: the bottle's base centre projects into the target region; the
bottle is upright (tilt below 15 degrees); the bottle never touched the box during execution (MuJoCo contacts,
checked every step); and the box moved less than 1 cm (nothing else pushed it out of the way). ``verdict_of`` is
that check as a pure function of an ``AvoidState``, the camera, the bottle's height and where the box stood.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from simpact.core import geometry as geo
from simpact.core.scene import GripperSpec, RigidObject, SceneSpec
from simpact.core.types import CameraSpec, Pose, Waypoint
from simpact.lab.camera import tripod_camera
from simpact.lab.tasks._common import distractors, down_quat, wp
from simpact.lab.verdict import Verdict
from simpact.lab.world import RigidTaskWorld, tilt_deg
from simpact.sim.mujoco.bodies import RigidBodies

TARGET_UV = ((360.0, 620.0), (280.0, 460.0))  # (u range, v range) in pixels of the 640x480 tripod image
GOAL_PIXEL = (480.0, 360.0)
TILT_MAX_DEG = 15.0
BOX_MOVE_MAX_M = 0.01
PUSH_Z_M = 0.02  # TCP height while pushing: the jaws touch the bottle 1-6 cm above the table
CRADLE_W_M = 0.04  # jaw opening while pushing: the bottle sits between the two fingertips
TRAVEL_Z_M = 0.28
PALM_HALF_M = 0.1  # the palm spans +-10 cm across the push line, 6-12 cm above the table while pushing
ORANGE = np.array([0.95, 0.5, 0.1])


def _half_width(size_m, yaw: float, direction) -> float:
    """Half the box footprint's extent across ``direction`` (xy): how far it reaches sideways from the line."""
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    n = np.array([-d[1], d[0]])
    ax, ay = np.array([np.cos(yaw), np.sin(yaw)]), np.array([-np.sin(yaw), np.cos(yaw)])
    return float(size_m[0] / 2 * abs(n @ ax) + size_m[1] / 2 * abs(n @ ay))


def table_point(camera: CameraSpec, u: float, v: float) -> np.ndarray:
    """The table point (z = 0, world frame) seen at pixel (u, v)."""
    K, T = camera.intrinsics, camera.T
    ray = T[:3, :3] @ np.array([(u - K.cx) / K.fx, (v - K.cy) / K.fy, 1.0])
    return T[:3, 3] - T[2, 3] / ray[2] * ray


def pixel_of(camera: CameraSpec, point_world) -> tuple[float, float]:
    """(u, v) pixel of a world point in the camera's image."""
    T_cam_world = geo.invert_transform(camera.T)
    p = geo.transform_points(T_cam_world, np.asarray(point_world, float)[None])
    uv = camera.intrinsics.project(p)[0]
    return float(uv[0]), float(uv[1])


@dataclass(frozen=True)
class AvoidState:
    """What the check reads, world frame: the bottle's pose (body z along its axis, origin at its centre), the
    box's centre in xy, and whether the bottle touched the box at any time during the execution."""

    orange_bottle: Pose
    box_xy_m: tuple[float, ...]
    touched_box: bool


def verdict_of(
    state: AvoidState, camera: CameraSpec, bottle_height_m: float, box_start_xy_m: Sequence[float]
) -> Verdict:
    """The avoid-obstacle success check, the target region taken in ``camera``'s image."""
    b = state.orange_bottle
    base = b.p - geo.quat_to_matrix(b.q)[:, 2] * bottle_height_m / 2
    u, v = pixel_of(camera, base)
    tilt = tilt_deg(b)
    touched = state.touched_box
    box_moved = float(np.linalg.norm(np.asarray(state.box_xy_m) - np.asarray(box_start_xy_m)))
    (u0, u1), (v0, v1) = TARGET_UV
    inside = u0 <= u <= u1 and v0 <= v <= v1
    metrics = {
        "u_px": u,
        "v_px": v,
        "in_target": inside,
        "tilt_deg": tilt,
        "touched_box": touched,
        "box_moved_m": box_moved,
    }
    if touched:
        return Verdict(False, "the bottle touched the box", metrics)
    if box_moved > BOX_MOVE_MAX_M:
        return Verdict(False, f"the box was moved {box_moved * 100:.1f} cm", metrics)
    if tilt > TILT_MAX_DEG:
        return Verdict(False, f"the bottle toppled (tilt {tilt:.0f} deg)", metrics)
    if not inside:
        return Verdict(
            False,
            f"the bottle stands at pixel ({u:.0f}, {v:.0f}), outside the image's bottom-right "
            f"target u in [{u0:.0f}, {u1:.0f}], v in [{v0:.0f}, {v1:.0f}]",
            metrics,
        )
    return Verdict(
        True,
        f"the bottle reached the image's bottom-right at pixel ({u:.0f}, {v:.0f}) without touching the box",
        metrics,
    )


class AvoidObstacle(RigidTaskWorld):
    name = "avoid_obstacle"
    instruction = "Push the orange bottle around the box to the image's bottom-right."

    @property
    def task_objects(self) -> tuple[str, ...]:
        return ("orange_bottle", "box")

    def contact_pairs(self) -> tuple[tuple[str, str], ...]:
        return (("orange_bottle", "box"),)

    def build_scene(self, rng: np.random.Generator) -> SceneSpec:
        cam = tripod_camera(rng)
        diam, h = float(rng.uniform(0.06, 0.07)), float(rng.uniform(0.15, 0.2))
        start = np.array([rng.uniform(0.41, 0.45), rng.uniform(-0.2, -0.1)])
        goal = table_point(cam, *GOAL_PIXEL)[:2]
        bs = (float(rng.uniform(0.08, 0.12)), float(rng.uniform(0.08, 0.12)), float(rng.uniform(0.08, 0.14)))
        mid = start + rng.uniform(0.45, 0.55) * (goal - start)
        line_yaw = float(np.arctan2(*(goal - start)[::-1]))
        box_yaw = line_yaw + float(rng.uniform(-0.4, 0.4))
        objects = [
            RigidObject(
                name="orange_bottle",
                shape="cylinder",
                size_m=(diam, diam, h),
                pose=Pose.from_xyz_rpy((*start, h / 2)),
                mass_kg=float(rng.uniform(0.2, 0.5)),
                friction=float(rng.uniform(0.3, 0.45)),
                rgba=(*np.clip(ORANGE + rng.normal(0, 0.035, 3), 0, 1), 1.0),
            ),
            RigidObject(
                name="box",
                shape="box",
                size_m=bs,
                pose=Pose.from_xyz_rpy((*mid, bs[2] / 2), yaw=box_yaw),
                mass_kg=float(rng.uniform(0.6, 1.5)),
                friction=float(rng.uniform(0.5, 0.7)),
                rgba=(*np.clip(np.array([0.8, 0.78, 0.72]) + rng.normal(0, 0.03, 3), 0, 1), 1.0),
            ),
        ]
        occupied = [(*mid, float(np.hypot(bs[0], bs[1]) / 2))]
        route = self._route(start, goal, mid, _half_width(bs, box_yaw, goal - start), diam / 2)[0]
        for a, b in zip(route[:-1], route[1:]):  # keep the pushes' swept band free
            for s in np.linspace(-0.2, 1, 10):
                occupied.append((*(a + s * (b - a)), 0.08))
        objects += distractors(rng, occupied, x_range=(0.3, 0.72), y_range=(-0.3, 0.3))
        grip = GripperSpec(start=Pose(position=(0.35, 0.0, 0.3), quat_wxyz=down_quat()), start_width_m=0.08)
        return SceneSpec(objects=tuple(objects), gripper=grip, cameras=(cam,))

    @staticmethod
    def _route(start, goal, box_xy, box_half: float, bottle_r: float):
        """Bottle-centre waypoints of a U around the box: sideways off the line, along it past the box, and back
        sideways onto the goal; the offset lets the gripper's 20 cm palm (which spans the push line) clear the
        box too. The U opens away from the camera, where the workspace has room."""
        d = (goal - start) / np.linalg.norm(goal - start)
        n = np.array([-d[1], d[0]])  # left of the line seen from above: away from the camera for a push to +y
        off = box_half + PALM_HALF_M + 0.015
        return [start, start + n * off, goal + n * off, goal], start + n * off

    # --- success -----------------------------------------------------------------------------------------
    def verdict_on(self, bodies: RigidBodies, scene: SceneSpec) -> Verdict:
        bottle = bodies.pose("orange_bottle")
        h = scene.object("orange_bottle").size_m[2]
        touched = bodies.touched_during("orange_bottle", "box")
        state = AvoidState(bottle, tuple(bodies.pose("box").position[:2]), touched)
        return verdict_of(state, self.camera, h, scene.object("box").pose.position[:2])

    # --- plans -------------------------------------------------------------------------------------------
    def _push_path(self, points) -> list[Waypoint]:
        """Push the bottle through bottle-centre ``points`` with the jaws cradling it, one straight push per
        segment; between segments back off, lift over everything and come down behind the bottle."""
        r = self.scene.object("orange_bottle").size_m[0] / 2
        lead = 0.01 + np.sqrt(max(r * r - (CRADLE_W_M / 2) ** 2, 0.0))  # TCP behind the bottle's centre
        out: list[Waypoint] = []
        for a, b in zip(points[:-1], points[1:]):
            e = (b - a) / np.linalg.norm(b - a)
            yaw = float(np.arctan2(e[1], e[0]))
            p0 = a - e * (lead + 0.05)
            p1 = b - e * lead
            back = p1 - e * 0.05
            dur = float(np.linalg.norm(b - a) / 0.08)
            out += [
                wp((*p0, TRAVEL_Z_M), CRADLE_W_M, 1.2, yaw),
                wp((*p0, PUSH_Z_M), CRADLE_W_M, 1.0, yaw),
                wp((*p1, PUSH_Z_M), CRADLE_W_M, max(dur, 1.0), yaw),
                wp((*back, PUSH_Z_M), CRADLE_W_M, 0.5, yaw),
                wp((*back, TRAVEL_Z_M), CRADLE_W_M, 0.9, yaw),
            ]
        return out

    def _layout(self):
        start = self.object_pose("orange_bottle").p[:2]
        goal = table_point(self.camera, *GOAL_PIXEL)[:2]
        box = self.scene.object("box")
        yaw = geo.quat_to_rpy(self.object_pose("box").q)[2]
        return start, goal, self.object_pose("box").p[:2], _half_width(box.size_m, yaw, goal - start)

    def reference_solution(self) -> list[Waypoint]:
        """Three pushes at low height around the box's far side (a U), then onto the target."""
        start, goal, box_xy, box_half = self._layout()
        r = self.scene.object("orange_bottle").size_m[0] / 2
        points, _ = self._route(start, goal, box_xy, box_half, r)
        return self._push_path(points)

    def naive_plan(self) -> list[Waypoint]:
        """One straight push from the bottle to the target: the bottle runs into the box."""
        start, goal, _, _ = self._layout()
        return self._push_path([start, goal])
