"""Pivoting: "Make the red pocky box lean vertically against the brown box."

A thin red box (14.5-16 x 7-8 x 2.2-2.6 cm, 60-150 g) lies flat with its long axis pointing at a heavy brown box
(8-12 cm deep, 18-25 cm wide, 8-11 cm tall, 2-4 kg) 4-8 cm beyond its far end. The support is shorter than the
red box so that a gripper holding the red box's top end clears it when the box stands up.

Success (the paper's "the red pocky box reaches vertical pose"), measured after execution and settling:
- the red box's long axis is within 20 degrees of the world vertical. Why 20: a box that *leans* cannot be
  exactly vertical; it stands at asin(d / L) from vertical with its foot d from the support, so 20 degrees
  admits feet up to 5 cm out for a 15 cm box, while a box propped at 45 degrees, or lying flat, fails;
- it touches the brown box (it leans against it) and its lower end is within 1 cm of the table;
- it is at rest (linear speed below 2 cm/s, angular below 0.5 rad/s) and the gripper does not touch it.

``verdict_of`` is that check as a pure function of a ``PivotState`` and the red box's size.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from simpact.core import geometry as geo
from simpact.core.scene import GripperSpec, RigidObject, SceneSpec
from simpact.core.types import Pose, Waypoint
from simpact.lab.camera import tripod_camera
from simpact.lab.tasks._common import distractors, down_quat, wp
from simpact.lab.verdict import Verdict
from simpact.lab.world import RigidTaskWorld
from simpact.sim.mujoco.bodies import RigidBodies

VERTICAL_TOL_DEG = 20.0
FOOT_TOL_M = 0.01
REST_LIN_M_S = 0.02
REST_ANG_RAD_S = 0.5
LEAN_DEG = 12.0  # how far from vertical the reference leaves the box, resting on the support
LEAN_MARGIN_DEG = 3.0  # the least lean beyond the box's tipping angle atan(T / L)
APPROACH_PITCH_RAD = np.radians(30.0)  # the grasp approaches the box's end 30 degrees below horizontal
RED = np.array([0.85, 0.12, 0.12])
BROWN = np.array([0.55, 0.35, 0.18])


@dataclass(frozen=True)
class PivotState:
    """What the pivoting check reads, world frame: the red box's pose (body x its long axis), whether it touches
    the brown box and the gripper now, and its speeds."""

    red_box: Pose
    touches_brown_box: bool
    held: bool
    speed_m_s: float
    angular_speed_rad_s: float


def verdict_of(state: PivotState, red_size_m: Sequence[float]) -> Verdict:
    """The pivoting success check for a red box of size (long, wide, thin) in metres."""
    pose = state.red_box
    R = geo.quat_to_matrix(pose.q)
    from_vertical = float(np.degrees(np.arccos(min(1.0, abs(R[2, 0])))))
    # Lowest corner of the box: its foot on the table.
    half = np.asarray(red_size_m) / 2
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
    foot_z = float((pose.p + corners @ R.T)[:, 2].min())
    touching, held = state.touches_brown_box, state.held
    lin, ang = state.speed_m_s, state.angular_speed_rad_s
    metrics = {
        "long_axis_from_vertical_deg": from_vertical,
        "foot_z_m": foot_z,
        "touches_brown_box": touching,
        "held": held,
        "speed_m_s": lin,
        "angular_speed_rad_s": ang,
    }
    if from_vertical > VERTICAL_TOL_DEG:
        return Verdict(
            False,
            f"the red box's long axis is {from_vertical:.0f} deg from vertical (limit {VERTICAL_TOL_DEG:.0f})",
            metrics,
        )
    if not touching:
        return Verdict(False, "the red box stands but does not lean against the brown box", metrics)
    if foot_z > FOOT_TOL_M:
        return Verdict(False, f"the red box's foot is {foot_z * 100:.1f} cm above the table", metrics)
    if held:
        return Verdict(False, "the gripper still holds the red box", metrics)
    if lin > REST_LIN_M_S or ang > REST_ANG_RAD_S:
        return Verdict(False, "the red box is still moving", metrics)
    return Verdict(True, f"the red box leans against the brown box, {from_vertical:.0f} deg from vertical", metrics)


def _near(rng, rgb) -> tuple[float, float, float, float]:
    r, g, bl = np.clip(rgb + rng.normal(0, 0.035, 3), 0, 1)
    return float(r), float(g), float(bl), 1.0


def _quat(yaw: float, pitch: float) -> tuple[float, float, float, float]:
    """TCP orientation Rz(yaw) Ry(pitch) as (w, x, y, z); pitch pi is straight down."""
    return tuple(geo.matrix_to_quat(geo.rpy_to_matrix(0.0, pitch, yaw)))


class Pivoting(RigidTaskWorld):
    name = "pivoting"
    instruction = "Make the red pocky box lean vertically against the brown box."

    @property
    def task_objects(self) -> tuple[str, ...]:
        return ("red_box", "brown_box")

    def build_scene(self, rng: np.random.Generator) -> SceneSpec:
        L, W, T = float(rng.uniform(0.145, 0.16)), float(rng.uniform(0.07, 0.08)), float(rng.uniform(0.022, 0.026))
        D, Wb, Hb = float(rng.uniform(0.08, 0.12)), float(rng.uniform(0.18, 0.25)), float(rng.uniform(0.08, 0.11))
        side = 1.0 if rng.random() < 0.5 else -1.0
        self.axis_yaw = side * np.pi / 2 + float(rng.uniform(-0.25, 0.25))  # red centre -> brown box
        u = np.array([np.cos(self.axis_yaw), np.sin(self.axis_yaw)])
        gap = float(rng.uniform(0.04, 0.08))
        red_xy = np.array([rng.uniform(0.45, 0.56), -side * rng.uniform(0.05, 0.1)])
        brown_xy = red_xy + u * (L / 2 + gap + D / 2)
        objects = [
            RigidObject(
                name="red_box",
                shape="box",
                size_m=(L, W, T),
                pose=Pose.from_xyz_rpy((*red_xy, T / 2), yaw=self.axis_yaw),
                mass_kg=float(rng.uniform(0.06, 0.15)),
                friction=float(rng.uniform(0.4, 0.6)),
                rgba=_near(rng, RED),
            ),
            RigidObject(
                name="brown_box",
                shape="box",
                size_m=(D, Wb, Hb),
                pose=Pose.from_xyz_rpy((*brown_xy, Hb / 2), yaw=self.axis_yaw + float(rng.normal(0, 0.04))),
                mass_kg=float(rng.uniform(2.0, 4.0)),
                friction=float(rng.uniform(0.6, 0.8)),
                rgba=_near(rng, BROWN),
            ),
        ]
        occupied = [
            (*red_xy, L / 2 + 0.03),
            (*brown_xy, np.hypot(D, Wb) / 2),
            (*(red_xy - u * (L / 2 + 0.06)), 0.07),
        ]  # where the gripper comes from
        objects += distractors(rng, occupied, x_range=(0.3, 0.68), y_range=(-0.3, 0.3))
        grip = GripperSpec(start=Pose(position=(0.35, 0.0, 0.3), quat_wxyz=down_quat()), start_width_m=0.08)
        return SceneSpec(objects=tuple(objects), gripper=grip, cameras=(tripod_camera(rng),))

    # --- success -----------------------------------------------------------------------------------------
    def verdict_on(self, bodies: RigidBodies, scene: SceneSpec) -> Verdict:
        size = scene.object("red_box").size_m
        lin, ang = bodies.speeds["red_box"]
        touching, held = bodies.in_contact("red_box", "brown_box"), bodies.held("red_box")
        return verdict_of(PivotState(bodies.pose("red_box"), touching, held, lin, ang), size)

    # --- plans -------------------------------------------------------------------------------------------
    def _frame(self):
        """Origin (the red box's near-end bottom centre), axis u toward the brown box, and the red box's size."""
        o = self.scene.object("red_box")
        pose = self.object_pose("red_box")
        R = geo.quat_to_matrix(pose.q)
        u = R[:, 0] * np.sign(np.dot(R[:2, 0], [np.cos(self.axis_yaw), np.sin(self.axis_yaw)]))
        u = np.array([u[0], u[1], 0.0]) / np.linalg.norm(u[:2])
        L, W, T = o.size_m
        origin = pose.p - u * L / 2 - np.array([0, 0, pose.p[2]])
        return origin, u, float(np.arctan2(u[1], u[0])), (L, W, T)

    def _gap(self, origin, u, L) -> float:
        """Distance from the red box's far end to the brown box's near face along u."""
        b = self.object_pose("brown_box").p
        D = self.scene.object("brown_box").size_m[0]
        return float(np.dot(b[:2] - origin[:2], u[:2]) - D / 2 - L)

    def reference_solution(self) -> list[Waypoint]:
        """Pinch the near end across its width (approaching along the box, 30 degrees down), slide or pull the
        box to the distance from the support that gives a stable lean, swing the held end up on a circle about
        the far bottom edge (turning the gripper with it) until the box stands, release, and push its top just
        past its tipping angle so that it falls onto the brown box."""
        origin, u, yaw, (L, W, T) = self._frame()
        beta = APPROACH_PITCH_RAD
        # Grasp 1.5 cm in from the end at mid-thickness, where the pads bear on the most of the side faces; 5 mm
        # below the top face, a thick box (2.5 cm) slipped out of the pinch during the swing.
        d, zg = 0.015, T / 2
        approach = np.array([u[0] * np.cos(beta), u[1] * np.cos(beta), -np.sin(beta)])
        pitch0 = np.pi / 2 + beta

        def at(s, z):
            return origin + u * s + np.array([0.0, 0.0, z])

        def w(pos, width, dur, pitch):
            return Waypoint(
                pose=Pose(position=tuple(float(v) for v in pos), quat_wxyz=_quat(yaw, pitch)),
                gripper_width_m=width,
                duration_s=dur,
            )

        grasp = at(d, zg)
        pre = grasp - 0.06 * approach
        out = [
            w(pre + [0, 0, 0.12], 0.1, 1.5, pitch0),
            w(pre, 0.1, 1.0, pitch0),
            w(grasp, 0.1, 0.7, pitch0),
            w(grasp, 0.0, 0.5, pitch0),
        ]
        # Slide (or pull) the box so that, stood on its end, it leans `lean` onto the support's top edge. The
        # lean must clear the tipping angle atan(T / L) (8-10 degrees), past which the box rests on the support
        # instead of standing back up, by a margin the push can hit without driving the box into the support.
        Hb = self.scene.object("brown_box").size_m[2]
        tip_over = np.arctan(T / L)
        lean = max(np.radians(LEAN_DEG), tip_over + np.radians(LEAN_MARGIN_DEG))
        gap_target = T + min(Hb, L) * np.tan(lean)
        shift = self._gap(origin, u, L) - gap_target
        out.append(w(at(d + shift, zg + 0.002), 0.0, max(0.6, abs(shift) / 0.08), pitch0))
        pivot_s = L + shift  # far bottom edge
        r0 = np.array([d - L, zg])  # TCP relative to the pivot in (s, z)
        for a in np.linspace(0, np.pi / 2, 11)[1:]:
            s = r0[0] * np.cos(a) + r0[1] * np.sin(a)
            z = -r0[0] * np.sin(a) + r0[1] * np.cos(a)
            out.append(w(at(pivot_s + s, z), 0.0, 0.3, pitch0 + a))
        last = out[-1].pose.p
        pitch = pitch0 + np.pi / 2
        out += [w(last, 0.0, 0.4, pitch), w(last, 0.1, 0.5, pitch), w(last + [0, 0, 0.04], 0.1, 0.5, pitch)]
        # The box now stands on its end: tip its top over with the closed jaws' front face (1 cm ahead of the
        # TCP), pushing along u just below the top end, to halfway between the tipping angle and the lean. Gravity
        # lays it on the support; pushing it further would lever its foot back about the support's edge.
        z_push = L - 0.015
        tip = (tip_over + lean) / 2 + np.radians(0.5)
        s0 = pivot_s + T  # the standing box's far bottom edge, about which it tips
        tip_s = s0 - T * np.cos(tip) + (z_push - T * np.sin(tip)) * np.tan(tip) - 0.01
        out += [
            wp(at(pivot_s - 0.035, L + 0.05), 0.0, 1.0, yaw),
            wp(at(pivot_s - 0.035, z_push), 0.0, 0.6, yaw),
            wp(at(tip_s, z_push), 0.0, 1.0, yaw),
            wp(at(tip_s, z_push), 0.0, 0.3, yaw),
            wp(at(pivot_s - 0.04, z_push), 0.0, 0.6, yaw),
            wp(at(pivot_s - 0.04, L + 0.08), 0.0, 0.6, yaw),
        ]
        return out

    def naive_plan(self) -> list[Waypoint]:
        """Push the near end straight at the support with closed jaws: the box only slides flat into it."""
        origin, u, yaw, (L, W, T) = self._frame()
        z = 0.015
        start = origin - u * 0.03 + [0, 0, z]
        end = origin + u * (self._gap(origin, u, L) + 0.02) + [0, 0, z]
        jaw_yaw = yaw + np.pi / 2  # jaws side by side across the push: a 2 cm wide pusher face
        return [
            wp(start + [0, 0, 0.15], 0.0, 1.5, jaw_yaw),
            wp(start, 0.0, 1.0, jaw_yaw),
            wp(end, 0.0, 1.5, jaw_yaw),
            wp(end - u * 0.05, 0.0, 0.6, jaw_yaw),
            wp(end - u * 0.05 + [0, 0, 0.15], 0.0, 0.8, jaw_yaw),
        ]
