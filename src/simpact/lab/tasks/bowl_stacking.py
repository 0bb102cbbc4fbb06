"""Bowl stacking: "Grasp the pink bowl at its edge and stack it with the blue bowl."

Two concave bowls (``shape="bowl"``: a base disc and a ring of slanted wall plates, so things can sit inside)
stand apart on the table. The pink bowl has a 12-14.5 cm rim diameter, 5-6.5 cm height and 5-8 mm walls; the
blue bowl is 10-30 % wider (at most 18 cm) and 5.5-7 cm tall. Masses 0.1-0.35 kg, frictions 0.4-0.7.

Success (the paper's "the pink bowl stably lies inside the blue bowl"), measured after execution and settling:
- the pink bowl's centre lies within the blue bowl's rim radius in xy;
- the pink bowl's bottom is above the blue bowl's bottom and below the blue bowl's rim (it is inside, not
  beside or on top of an upturned blue bowl);
- the pink bowl's tilt from upright is below 25 degrees;
- it is at rest (linear speed below 2 cm/s, angular below 0.5 rad/s);
- the gripper does not touch it (it lies there by itself, released).

``verdict_of`` is that check as a pure function of a ``BowlState`` and the two bowls' sizes.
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
from simpact.lab.world import RigidTaskWorld, tilt_deg
from simpact.sim.mujoco.bodies import RigidBodies

TILT_MAX_DEG = 25.0
REST_LIN_M_S = 0.02
REST_ANG_RAD_S = 0.5
PINK = np.array([0.95, 0.55, 0.7])
BLUE = np.array([0.2, 0.4, 0.85])
GRASP_DEPTH_M = 0.02  # TCP below the rim when closing on the wall
CARRY_Z_M = 0.22


@dataclass(frozen=True)
class BowlState:
    """What the stacking check reads, world frame: both bowls' poses (body frame at the bowl's geometric centre,
    z up through its opening), the pink bowl's speeds and whether the gripper touches it."""

    pink_bowl: Pose
    blue_bowl: Pose
    pink_speed_m_s: float
    pink_angular_speed_rad_s: float
    pink_held: bool


def _bottom_z(pose: Pose, height_m: float) -> float:
    """World z of the centre of a bowl's underside (its body frame is at the geometric centre)."""
    return float(pose.position[2] - geo.quat_to_matrix(pose.q)[2, 2] * height_m / 2)


def verdict_of(state: BowlState, pink_size_m: Sequence[float], blue_size_m: Sequence[float]) -> Verdict:
    """The bowl stacking success check for bowls of sizes (rim diameter, rim diameter, height) in metres."""
    pink, blue = state.pink_bowl, state.blue_bowl
    rim_r = blue_size_m[0] / 2
    d_xy = float(np.hypot(pink.position[0] - blue.position[0], pink.position[1] - blue.position[1]))
    pink_bottom, blue_bottom = _bottom_z(pink, pink_size_m[2]), _bottom_z(blue, blue_size_m[2])
    blue_rim = blue_bottom + blue_size_m[2]
    tilt = tilt_deg(pink)
    lin, ang, held = state.pink_speed_m_s, state.pink_angular_speed_rad_s, state.pink_held
    metrics = {
        "xy_offset_m": d_xy,
        "blue_rim_radius_m": rim_r,
        "pink_bottom_above_blue_bottom_m": pink_bottom - blue_bottom,
        "pink_bottom_below_blue_rim_m": blue_rim - pink_bottom,
        "tilt_deg": tilt,
        "speed_m_s": lin,
        "angular_speed_rad_s": ang,
        "held": held,
    }
    if d_xy > rim_r:
        return Verdict(
            False,
            f"the pink bowl is {d_xy * 100:.1f} cm from the blue bowl's centre, outside its {rim_r * 100:.1f} cm rim",
            metrics,
        )
    if pink_bottom <= blue_bottom:
        return Verdict(False, "the pink bowl is not above the blue bowl's bottom", metrics)
    if pink_bottom >= blue_rim:
        return Verdict(False, "the pink bowl sits above the blue bowl's rim, not inside it", metrics)
    if tilt > TILT_MAX_DEG:
        return Verdict(False, f"the pink bowl is tilted {tilt:.0f} deg (limit {TILT_MAX_DEG:.0f})", metrics)
    if held:
        return Verdict(False, "the gripper still holds the pink bowl", metrics)
    if lin > REST_LIN_M_S or ang > REST_ANG_RAD_S:
        return Verdict(False, "the pink bowl is still moving", metrics)
    return Verdict(
        True,
        f"the pink bowl rests inside the blue bowl ({d_xy * 100:.1f} cm off centre, tilt {tilt:.0f} deg)",
        metrics,
    )


def _near(rng, rgb) -> tuple[float, float, float, float]:
    r, g, bl = np.clip(rgb + rng.normal(0, 0.04, 3), 0, 1)
    return float(r), float(g), float(bl), 1.0


class BowlStacking(RigidTaskWorld):
    name = "bowl_stacking"
    instruction = "Grasp the pink bowl at its edge and stack it with the blue bowl."

    @property
    def task_objects(self) -> tuple[str, ...]:
        return ("pink_bowl", "blue_bowl")

    def build_scene(self, rng: np.random.Generator) -> SceneSpec:
        dp, hp = float(rng.uniform(0.12, 0.145)), float(rng.uniform(0.05, 0.065))
        db, hb = float(min(dp * rng.uniform(1.1, 1.3), 0.18)), float(rng.uniform(0.055, 0.07))
        side = 1.0 if rng.random() < 0.5 else -1.0  # pink on the right (+y) or the left
        pink_xy = (float(rng.uniform(0.42, 0.56)), side * float(rng.uniform(0.1, 0.17)))
        blue_xy = (float(rng.uniform(0.42, 0.56)), -side * float(rng.uniform(0.08, 0.15)))
        objects = [
            RigidObject(
                name="pink_bowl",
                shape="bowl",
                size_m=(dp, dp, hp),
                pose=Pose.from_xyz_rpy((*pink_xy, hp / 2), yaw=float(rng.uniform(0, np.pi))),
                wall_thickness_m=float(rng.uniform(0.005, 0.008)),
                mass_kg=float(rng.uniform(0.1, 0.3)),
                friction=float(rng.uniform(0.4, 0.7)),
                rgba=_near(rng, PINK),
            ),
            RigidObject(
                name="blue_bowl",
                shape="bowl",
                size_m=(db, db, hb),
                pose=Pose.from_xyz_rpy((*blue_xy, hb / 2), yaw=float(rng.uniform(0, np.pi))),
                wall_thickness_m=float(rng.uniform(0.005, 0.008)),
                mass_kg=float(rng.uniform(0.15, 0.35)),
                friction=float(rng.uniform(0.4, 0.7)),
                rgba=_near(rng, BLUE),
            ),
        ]
        occupied = [(*pink_xy, dp / 2 + 0.04), (*blue_xy, db / 2 + 0.02)]
        objects += distractors(rng, occupied, x_range=(0.3, 0.68), y_range=(-0.3, 0.3))
        grip = GripperSpec(start=Pose(position=(0.35, 0.0, 0.3), quat_wxyz=down_quat()), start_width_m=0.08)
        return SceneSpec(objects=tuple(objects), gripper=grip, cameras=(tripod_camera(rng),))

    # --- success -----------------------------------------------------------------------------------------
    def verdict_on(self, bodies: RigidBodies, scene: SceneSpec) -> Verdict:
        pink, blue = bodies.pose("pink_bowl"), bodies.pose("blue_bowl")
        lin, ang = bodies.speeds["pink_bowl"]
        state = BowlState(pink, blue, lin, ang, bodies.held("pink_bowl"))
        return verdict_of(state, scene.object("pink_bowl").size_m, scene.object("blue_bowl").size_m)

    # --- plans -------------------------------------------------------------------------------------------
    def _pick_and_place(self, grasp_xy, yaw: float, open_w: float, grasp_z: float) -> list[Waypoint]:
        """Descend at ``grasp_xy`` with the jaws ``open_w`` apart, close, lift, carry so that the pink bowl's
        centre comes over the blue bowl's, lower, release and retreat."""
        pink = self.object_pose("pink_bowl").p
        blue = self.object_pose("blue_bowl").p
        hb = self.scene.object("blue_bowl").size_m[2]
        hp = self.scene.object("pink_bowl").size_m[2]
        offset = np.asarray(grasp_xy) - pink[:2]  # TCP relative to the pink bowl's centre
        place_xy = blue[:2] + offset
        # Release with the pink bowl's bottom about 1.5 cm above the blue bowl's inner bottom.
        place_z = grasp_z + (hb * 0.35 + 0.015)
        lift_z = max(CARRY_Z_M, grasp_z + hb + 0.06)
        gx, gy = grasp_xy
        px, py = place_xy
        _ = hp
        return [
            wp((gx, gy, grasp_z + 0.08), open_w, 1.5, yaw),
            wp((gx, gy, grasp_z), open_w, 1.0, yaw),
            wp((gx, gy, grasp_z), 0.0, 0.6, yaw),
            wp((gx, gy, lift_z), 0.0, 1.0, yaw),
            wp((px, py, lift_z), 0.0, 1.5, yaw),
            wp((px, py, place_z), 0.0, 1.0, yaw),
            wp((px, py, place_z), 0.07, 0.5, yaw),
            wp((px, py, lift_z), 0.07, 0.8, yaw),
        ]

    def reference_solution(self) -> list[Waypoint]:
        """Straddle the wall on the side facing the robot with the jaws open radially, pinch it, carry."""
        o = self.scene.object("pink_bowl")
        pink = self.object_pose("pink_bowl").p
        R, H, t = o.size_m[0] / 2, o.size_m[2], o.wall_thickness_m
        theta = np.pi  # the side toward the robot (-x): the palm then stays clear of the bowl
        rim_top = pink[2] + H / 2
        grasp_z = rim_top - GRASP_DEPTH_M
        # Wall mid-surface radius at the height the jaws close on (1 cm below the TCP on average).
        rb = 0.55 * R
        r_wall = rb + (R - rb) * (grasp_z - 0.01 - (pink[2] - H / 2)) / H - t / 2
        gxy = pink[:2] + r_wall * np.array([np.cos(theta), np.sin(theta)])
        return self._pick_and_place(gxy, theta + np.pi / 2, 0.06, grasp_z)

    def naive_plan(self) -> list[Waypoint]:
        """Grasp at the bowl's centre, as for a solid object: the jaws close on nothing inside the bowl."""
        o = self.scene.object("pink_bowl")
        pink = self.object_pose("pink_bowl").p
        grasp_z = pink[2] + o.size_m[2] / 2 - GRASP_DEPTH_M
        return self._pick_and_place(pink[:2], 0.0, 0.08, grasp_z)
