"""Non-toppling push: "Push the white carton forward to align horizontally with the others."

Three coloured cartons stand in a row across the table (along y) at x = x_line; the white carton stands
behind the row (smaller x). Forward is +x, away from the robot. Success (the paper's): the white carton
does not topple (tilt from vertical below 15 degrees at rest) and its centre ends within +-2 cm of the
row in x (the mean x of the other cartons). ``verdict_of`` is that check as a pure function of a ``PushState``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from simpact.core.scene import GripperSpec, RigidObject, SceneSpec
from simpact.core.types import Pose, Waypoint
from simpact.lab.camera import tripod_camera
from simpact.lab.tasks._common import distractors, down_quat, wp
from simpact.lab.verdict import Verdict
from simpact.lab.world import RigidTaskWorld, tilt_deg
from simpact.sim.mujoco.bodies import RigidBodies

ALIGN_TOL_M = 0.02
TOPPLE_DEG = 15.0
OTHER_COLOURS = [(0.85, 0.2, 0.2, 1.0), (0.2, 0.45, 0.85, 1.0), (0.95, 0.6, 0.1, 1.0)]  # red, blue, orange
ROW = ("carton_1", "carton_2", "carton_3")


@dataclass(frozen=True)
class PushState:
    """What the push check reads, world frame: the white carton's pose and the x of the row cartons' centres."""

    white_carton: Pose
    row_x_m: tuple[float, ...]


def verdict_of(state: PushState) -> Verdict:
    """The non-toppling push success check: upright (tilt at most 15 degrees) and within 2 cm of the row in x."""
    tilt = tilt_deg(state.white_carton)
    err = state.white_carton.position[0] - float(np.mean(state.row_x_m))
    metrics = {"tilt_deg": tilt, "alignment_error_m": err}
    if tilt > TOPPLE_DEG:
        return Verdict(False, f"the white carton toppled (tilt {tilt:.0f} deg)", metrics)
    if abs(err) > ALIGN_TOL_M:
        where = "short of" if err < 0 else "past"
        return Verdict(False, f"the white carton stopped {abs(err) * 100:.1f} cm {where} the row", metrics)
    return Verdict(True, f"upright and aligned within {abs(err) * 100:.1f} cm", metrics)


class NonTopplingPush(RigidTaskWorld):
    name = "non_toppling_push"
    instruction = "Push the white carton forward to align horizontally with the others."

    @property
    def task_objects(self) -> tuple[str, ...]:
        return ("white_carton", "carton_1", "carton_2", "carton_3")

    def build_scene(self, rng: np.random.Generator) -> SceneSpec:
        self.x_line = float(rng.uniform(0.52, 0.6))
        gap = float(rng.uniform(0.07, 0.14))  # how far behind the row the white carton starts
        w = float(rng.uniform(0.065, 0.085))
        h = float(rng.uniform(0.18, 0.24))
        y0 = float(rng.uniform(-0.08, 0.08))
        objects = [
            RigidObject(
                name="white_carton",
                shape="box",
                size_m=(w, w, h),
                pose=Pose.from_xyz_rpy((self.x_line - gap, y0, h / 2), yaw=float(rng.uniform(-0.12, 0.12))),
                mass_kg=float(rng.uniform(0.3, 1.0)),
                friction=float(rng.uniform(0.3, 0.5)),
                rgba=(0.95, 0.95, 0.93, 1.0),
            )
        ]
        occupied = [(self.x_line - gap, y0, w)]
        side = [-1, 1, 2 if rng.random() < 0.5 else -2]
        for i, s in enumerate(side):
            wo, ho = float(rng.uniform(0.065, 0.085)), float(rng.uniform(0.16, 0.24))
            y = y0 + s * float(rng.uniform(0.12, 0.14))
            objects.append(
                RigidObject(
                    name=f"carton_{i + 1}",
                    shape="box",
                    size_m=(wo, wo, ho),
                    pose=Pose.from_xyz_rpy(
                        (self.x_line + rng.normal(0, 0.002), y, ho / 2), yaw=float(rng.normal(0, 0.05))
                    ),
                    mass_kg=float(rng.uniform(0.3, 1.0)),
                    friction=0.5,
                    rgba=OTHER_COLOURS[i],
                )
            )
            occupied.append((self.x_line, y, wo))
        objects += distractors(rng, occupied, x_range=(0.3, 0.45), y_range=(-0.3, 0.3))
        grip = GripperSpec(start=Pose(position=(0.35, y0, 0.3), quat_wxyz=down_quat()), start_width_m=0.08)
        return SceneSpec(objects=tuple(objects), gripper=grip, cameras=(tripod_camera(rng),))

    def _row_x(self) -> float:
        return float(np.mean([self.object_pose(n).position[0] for n in ROW]))

    def verdict_on(self, bodies: RigidBodies, scene: SceneSpec) -> Verdict:
        white = bodies.pose("white_carton")
        return verdict_of(PushState(white, tuple(bodies.pose(n).position[0] for n in ROW)))

    def _push(self, z_push: float) -> list[Waypoint]:
        c = self.object_pose("white_carton").position
        half = self.scene.object("white_carton").size_m[0] / 2
        # Finger front face is 1 cm ahead of the TCP (closed jaws are 2 cm deep along x).
        x_start = c[0] - half - 0.01 - 0.03
        x_end = self._row_x() - half - 0.01
        y = c[1]
        return [
            wp((x_start, y, 0.3), 0.0, 1.5),
            wp((x_start, y, z_push), 0.0, 1.5),
            wp((x_end, y, z_push), 0.0, 2.5),
            wp((x_end - 0.05, y, z_push), 0.0, 0.6),
            wp((x_end - 0.05, y, 0.3), 0.0, 1.0),
        ]

    def reference_solution(self) -> list[Waypoint]:
        """Push near the base (TCP 3 cm above the table): friction cannot tip it."""
        return self._push(0.03)

    def naive_plan(self) -> list[Waypoint]:
        """Push near the top: the friction torque at the base tips the carton over."""
        h = self.scene.object("white_carton").size_m[2]
        return self._push(h - 0.025)
