"""Shape dough: "Squeeze the Play-Doh to a square shape with equal sides."

Ground truth: a Play-Doh log, a MuJoCo 3D flex block (``simpact.sim.mujoco.flex_dough``: trilinear dofs,
elasticity with von Mises plasticity via ``yield``, so it keeps a squeezed shape), 7.5-8.6 cm long, 3.2-3.75 cm wide
(a footprint of 2:1 or more) and 2.5-3.2 cm tall, in a Play-Doh colour, lying on the table at a random yaw.
True Young's modulus, yield stress, Poisson ratio, mass and friction are randomized. The gripper carries the
"paddle" tool: two 8 cm wide flat jaws.

Success (the paper's): the footprint's two sides have a ratio of at most 1.5. Sides are measured by
``simpact.sim.measures.particles.dough_side_ratio``: the flex's vertices are projected onto the table and the
minimum-area rectangle enclosing their convex hull gives sides ``a >= b``; ratio ``a / b``.
"""

from __future__ import annotations

import numpy as np

from simpact.core.scene import GripperSpec, SceneSpec
from simpact.core.types import Pose, Waypoint
from simpact.lab.camera import tripod_camera
from simpact.lab.tasks._common import distractors, down_quat, wp
from simpact.lab.verdict import Verdict
from simpact.lab.world import TaskWorld
from simpact.sim.measures.particles import dough_side_ratio
from simpact.sim.mujoco.flex_dough import VERTEX_RADIUS_M, add_flex_dough, flex_dough_vertices
from simpact.sim.mujoco.gl import mujoco

SIDE_RATIO_MAX = 1.5
DOUGH_COLOURS = {
    "yellow": (0.97, 0.82, 0.15, 1.0),
    "pink": (0.95, 0.45, 0.65, 1.0),
    "blue": (0.2, 0.45, 0.9, 1.0),
    "green": (0.3, 0.75, 0.3, 1.0),
    "purple": (0.6, 0.35, 0.8, 1.0),
}
PADDLE_Z_M = 0.0115  # TCP height when squeezing: the paddles' lower edges (1 cm below the TCP) 1.5 mm above the table
# Collision radius of the dough's vertices: the bottom row's spheres (centres 3 mm up) reach above the paddles'
# lower edges, so a paddle cannot slide under the bottom row and trap the dough.
OPEN_M = 0.1


def dough_verdict(points_m: np.ndarray) -> Verdict:
    """The shape_dough success check on the dough's points (N, 3), world metres."""
    r = dough_side_ratio(points_m)
    metrics = {
        "side_ratio": r["ratio"],
        "side_a_m": r["a_m"],
        "side_b_m": r["b_m"],
        "yaw_rad": r["yaw_rad"],
        "rectangularity": r["rectangularity"],
    }
    if r["ratio"] <= SIDE_RATIO_MAX:
        return Verdict(
            True,
            f"square enough: sides {r['a_m'] * 100:.1f} x {r['b_m'] * 100:.1f} cm "
            f"(ratio {r['ratio']:.2f} <= {SIDE_RATIO_MAX})",
            metrics,
        )
    return Verdict(
        False,
        f"not square: sides {r['a_m'] * 100:.1f} x {r['b_m'] * 100:.1f} cm (ratio {r['ratio']:.2f} > {SIDE_RATIO_MAX})",
        metrics,
    )


def plastic_rest_update(model, adr: int, n: int, X: np.ndarray, eps_yield: float) -> float:
    """Move the flex's rest nodes ``model.flex_node0[adr:adr+n]`` towards the current nodes ``X`` (n, 3) so that
    the remaining (elastic) strain is at most ``eps_yield``; returns the strain before the update."""
    X0 = model.flex_node0[adr : adr + n]
    c, c0 = X.mean(axis=0), X0.mean(axis=0)
    A, B = X0 - c0, X - c
    U, _, Vt = np.linalg.svd(B.T @ A)  # the rotation R minimising |R A - B| (Kabsch)
    R = U @ np.diag([1.0, 1.0, float(np.sign(np.linalg.det(U @ Vt)))]) @ Vt
    D = B @ R - A  # deformation in the rest shape's own frame, rigid motion removed
    ref = np.maximum(np.linalg.norm(A, axis=1), 1e-9)
    eps = float(np.max(np.linalg.norm(D, axis=1) / ref))
    if eps > eps_yield:
        model.flex_node0[adr : adr + n] = X0 + (1.0 - eps_yield / eps) * D
    return eps


class ShapeDough(TaskWorld):
    name = "shape_dough"
    instruction = "Squeeze the Play-Doh to a square shape with equal sides."
    timestep_s = 0.002
    settle_s = 0.6

    @property
    def task_objects(self) -> tuple[str, ...]:
        return ("play_doh",)

    def build_scene(self, rng: np.random.Generator) -> SceneSpec:
        # Long side under 8.6 cm so the open paddles (10 cm) straddle it; footprint ratio 2 to 2.7.
        self.size = (
            float(rng.uniform(0.075, 0.086)),
            float(rng.uniform(0.032, 0.0375)),
            float(rng.uniform(0.025, 0.032)),
        )
        self.yaw = float(rng.uniform(-np.pi / 2, np.pi / 2))
        self.center = (float(rng.uniform(0.42, 0.56)), float(rng.uniform(-0.1, 0.1)))
        self.young = float(rng.uniform(0.8e4, 1.5e4))  # stiffer is unstable with MuJoCo's explicit flex at 2 ms
        self.yield_pa = float(rng.uniform(1.0e3, 2.0e3))
        self.poisson = float(rng.uniform(0.38, 0.45))
        self.density = float(rng.uniform(1200.0, 1500.0))
        self.mass = self.density * float(np.prod(self.size))
        self.friction = float(rng.uniform(0.6, 1.0))
        self.colour = str(rng.choice(list(DOUGH_COLOURS)))
        objs = distractors(rng, [(*self.center, 0.09)], x_range=(0.3, 0.7), y_range=(-0.28, 0.28))
        grip = GripperSpec(
            start=Pose(position=(self.center[0] - 0.1, self.center[1], 0.25), quat_wxyz=down_quat()),
            start_width_m=OPEN_M,
            tool="paddle",
            finger_friction=1.0,
        )  # the paddles grip the dough: it must not turn between them
        return SceneSpec(objects=tuple(objs), gripper=grip, cameras=(tripod_camera(rng),))

    def add_extras(self, spec: mujoco.MjSpec) -> None:
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_EULER  # flex elasticity is explicit in MuJoCo 4
        self._flex = add_flex_dough(
            spec,
            "play_doh",
            (*self.center, self.size[2] / 2 + VERTEX_RADIUS_M + 0.001),
            self.size,
            yaw_rad=self.yaw,
            mass_kg=self.mass,
            young_pa=self.young,
            poisson=self.poisson,
            yield_pa=self.yield_pa,
            friction=self.friction,
            rgba=DOUGH_COLOURS[self.colour],
        )

    # --- plasticity --------------------------------------------------------------------------------------
    def _nodes(self) -> tuple[int, int, np.ndarray]:
        m = self.model
        fid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_FLEX, self._flex)
        a = int(m.flex_nodeadr[fid])
        return fid, a, m.flex_nodebodyid[a : a + int(m.flex_nodenum[fid])]

    def reset(self) -> None:
        if hasattr(self, "_flex"):
            _, a, nb = self._nodes()
            if not hasattr(self, "_node0_built"):
                self._node0_built = np.array(self.model.flex_node0[a : a + len(nb)])
            self.model.flex_node0[a : a + len(nb)] = self._node0_built
        super().reset()

    def on_control(self, width_cmd_m: float) -> None:
        """Von Mises-like plastic flow of the block's rest shape: MuJoCo 4.0.1's ``yield`` has no effect on a
        trilinear flex (measured: a block squeezed by 35 % springs fully back), so here the rest positions of the
        8 nodes (``flex_node0``) follow the current ones wherever a node's strain exceeds the yield strain
        ``yield / young``; the elastic part that remains is exactly the yield strain. Strain is the nodes'
        displacement from the rest shape with the block's rigid motion removed (translation and the best-fit
        rotation, Kabsch), over their rest distance from the centre: a block that only turns (the paddles close
        off its axis, or it spins as they open) is not strained, and its rest shape is never sheared by a
        rotation taken in part."""
        plastic_rest_update(
            self.model,
            self._nodes()[1],
            len(self._nodes()[2]),
            self.data.xpos[self._nodes()[2]],
            self.yield_pa / self.young,
        )

    def deformable_points(self) -> dict[str, np.ndarray]:
        return {"play_doh": flex_dough_vertices(self.model, self.data, self._flex)}

    def ground_truth(self) -> dict[str, dict]:
        out = super().ground_truth()
        out["play_doh"].update(
            size_m=self.size,
            yaw_rad=self.yaw,
            mass_kg=self.mass,
            young_pa=self.young,
            yield_pa=self.yield_pa,
            poisson=self.poisson,
            friction=self.friction,
            colour=self.colour,
        )
        return out

    def verdict(self) -> Verdict:
        return dough_verdict(self.deformable_points()["play_doh"])

    # --- plans -------------------------------------------------------------------------------------------
    def _squeeze(self, center_xy, axis_yaw: float, width_m: float, hold_s: float = 0.6) -> list[Waypoint]:
        """Open paddles straddling the dough along ``axis_yaw``, down, close to ``width_m``, hold, open, up."""
        yaw = axis_yaw + np.pi / 2  # the jaws open along the gripper's y axis
        p = np.asarray(center_xy, float)
        return [
            wp((*p, 0.09), OPEN_M, 0.9, yaw),
            wp((*p, PADDLE_Z_M), OPEN_M, 0.6, yaw),
            wp((*p, PADDLE_Z_M), width_m, 1.8, yaw),
            wp((*p, PADDLE_Z_M), width_m, hold_s, yaw),
            wp((*p, PADDLE_Z_M), OPEN_M, 0.5, yaw),
            wp((*p, 0.09), OPEN_M, 0.5, yaw),
        ]

    def _footprint(self) -> dict:
        return dough_side_ratio(self.deformable_points()["play_doh"])

    def reference_solution(self) -> list[Waypoint]:
        """Two perpendicular squeezes: the long side down to a bit under the short one (the dough springs back a
        little and bulges sideways), then the other side to even out what the first made longer."""
        fp = self._footprint()
        c = self.deformable_points()["play_doh"][:, :2].mean(axis=0)
        a, b, yaw = fp["a_m"], fp["b_m"], fp["yaw_rad"]
        target = 0.5 * (a + b) * 0.72
        return (
            self._squeeze(c, yaw, target)
            + self._squeeze(c, yaw + np.pi / 2, max(b * 0.95, target))
            + [wp((c[0] - 0.1, c[1], 0.25), OPEN_M, 0.6, 0.0)]
        )

    def naive_plan(self) -> list[Waypoint]:
        """One squeeze across the short side: the log only gets longer."""
        fp = self._footprint()
        c = self.deformable_points()["play_doh"][:, :2].mean(axis=0)
        return self._squeeze(c, fp["yaw_rad"] + np.pi / 2, fp["b_m"] * 0.6) + [
            wp((c[0] - 0.1, c[1], 0.25), OPEN_M, 0.6)
        ]
