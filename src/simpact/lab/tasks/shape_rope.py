"""Shape rope: "Grab the free end of the rope and arrange the rope to a U shape."

Ground truth: a MuJoCo flex rope (``simpact.sim.mujoco.flex_rope``: inextensible edges, bending elasticity,
table friction), 40-60 cm long and 9 mm thick, in a random bright colour, lying nearly straight on the table.
One end runs into a heavy grey clamp block (the end vertex is pinned at the block's face), so "the free end" is
the other one. True mass, bending stiffness and friction are randomized.

Success (the paper's): the opening ratio of the rope's final centreline lies in [0.5, 2.0] and the rope lies on
one side of its chord. The ratio is ``simpact.sim.measures.rope``'s: on the centreline projected onto the table,
width ``w`` = distance between the two end points, depth ``d`` = largest perpendicular distance from the chord
through the ends to the rope on the side that holds most of it; ratio ``w / d`` (inf for a straight rope). A
U is about as wide as it is deep (ratio near 1); a straight or L-shaped rope is shallow (ratio above 2); a hairpin
folded shut is narrow (ratio below 0.5).
"""

from __future__ import annotations

import numpy as np

from simpact.core.scene import GripperSpec, RigidObject, SceneSpec
from simpact.core.types import Pose, Waypoint, WorkspaceLimits
from simpact.lab.camera import tripod_camera
from simpact.lab.tasks._common import distractors, down_quat, wp
from simpact.lab.verdict import Verdict
from simpact.lab.world import TaskWorld
from simpact.sim.gripper_geometry import JAWS
from simpact.sim.measures.rope import U_RATIO_RANGE, rope_metrics
from simpact.sim.mujoco.flex_rope import add_flex_rope, flex_rope_centerline, max_stable_young_pa
from simpact.sim.mujoco.gl import mujoco

ROPE_RADIUS_M = 0.0045
ROPE_COLOURS = {
    "red": (0.85, 0.15, 0.15, 1.0),
    "orange": (0.95, 0.5, 0.1, 1.0),
    "blue": (0.15, 0.35, 0.9, 1.0),
    "magenta": (0.85, 0.2, 0.65, 1.0),
    "cyan": (0.1, 0.75, 0.85, 1.0),
}
CLAMP_SIZE_M = (0.06, 0.08, 0.045)
GRASP_Z_M = 0.012  # TCP height for grasping: finger tips (1 cm beyond the TCP) 2 mm above the table
# Commanded width when holding: the rope's diameter (the grasp is a connect constraint, see add_extras; jaws that
# also squeeze the 1 g vertex fight it and destabilize the rope).
HOLD_WIDTH_M = 2 * ROPE_RADIUS_M


def rope_verdict(centerline_m: np.ndarray) -> Verdict:
    """The shape_rope success check on an ordered centreline (N, 3), world metres."""
    m = rope_metrics(centerline_m)
    lo, hi = U_RATIO_RANGE
    metrics = {
        "opening_ratio": m["ratio"],
        "width_m": m["width_m"],
        "depth_m": m["depth_m"],
        "length_m": m["length_m"],
        "same_side": m["same_side"],
    }
    if not m["same_side"]:
        return Verdict(False, f"the rope crosses its chord (an S, not a U; ratio {m['ratio']:.2f})", metrics)
    if m["ratio"] > hi:
        return Verdict(False, f"too shallow for a U: opening ratio {m['ratio']:.2f} > {hi}", metrics)
    if m["ratio"] < lo:
        return Verdict(False, f"folded too narrow for a U: opening ratio {m['ratio']:.2f} < {lo}", metrics)
    return Verdict(True, f"a U shape: opening ratio {m['ratio']:.2f} in [{lo}, {hi}]", metrics)


class ShapeRope(TaskWorld):
    name = "shape_rope"
    instruction = "Grab the free end of the rope and arrange the rope to a U shape."
    timestep_s = 0.002
    settle_s = 0.8

    @property
    def task_objects(self) -> tuple[str, ...]:
        return ("clamp", "rope")

    def build_scene(self, rng: np.random.Generator) -> SceneSpec:
        self.length = float(rng.uniform(0.4, 0.6))
        self.n_vert = 32
        self.rope_yaw = float(rng.uniform(-0.5, 0.5)) + (np.pi if rng.random() < 0.5 else 0.0)
        d = np.array([np.cos(self.rope_yaw), np.sin(self.rope_yaw)])
        mid = np.array([rng.uniform(0.45, 0.55), rng.uniform(-0.06, 0.06)])
        # The U opens to the side with more table room; the reference bends toward it.
        nrm = np.array([-d[1], d[0]])
        self.bend_side = 1.0 if np.dot(nrm, [0.5, 0.0] - mid) + rng.normal(0, 0.02) >= 0 else -1.0
        mid = self._fit_in_workspace(mid, d, self.bend_side * nrm)
        self.anchor_xy = mid - d * self.length / 2
        # Nearly straight: a gentle random bow of up to 1.5 cm.
        s = np.linspace(0.0, 1.0, self.n_vert)
        bow = rng.uniform(-0.015, 0.015) * np.sin(np.pi * s)
        xy = self.anchor_xy + np.outer(s * self.length, d) + np.outer(bow, nrm)
        self.rope_start = np.column_stack([xy, np.full(self.n_vert, ROPE_RADIUS_M + 0.0005)])
        self.rope_mass = float(rng.uniform(0.02, 0.04))
        self.rope_young_fraction = float(rng.uniform(0.1, 0.3))  # of the explicit stability limit: see add_extras
        self.rope_friction = float(rng.uniform(0.5, 0.9))
        self.colour = str(rng.choice(list(ROPE_COLOURS)))
        clamp_xy = self.anchor_xy - d * (CLAMP_SIZE_M[0] / 2 + 0.002)
        clamp = RigidObject(
            name="clamp",
            shape="box",
            size_m=CLAMP_SIZE_M,
            pose=Pose.from_xyz_rpy((*clamp_xy, CLAMP_SIZE_M[2] / 2), yaw=self.rope_yaw),
            mass_kg=2.0,
            friction=0.8,
            fixed=True,
            rgba=(0.35, 0.36, 0.38, 1.0),
        )
        # Keep distractors off the rope, the clamp and the area the U sweeps.
        occupied = [(*clamp_xy, 0.06)] + [
            (*(self.anchor_xy + t * d + self.bend_side * k * nrm), 0.06)
            for t in np.linspace(0, self.length, 5)
            for k in (0.0, 0.12, 0.24)
        ]
        objs = distractors(rng, occupied, x_range=(0.28, 0.72), y_range=(-0.32, 0.32))
        grip = GripperSpec(
            start=Pose(position=(*(mid - 0.1 * d), 0.25), quat_wxyz=down_quat(self.rope_yaw)), start_width_m=0.08
        )
        return SceneSpec(objects=(clamp, *objs), gripper=grip, cameras=(tripod_camera(rng),))

    def _fit_in_workspace(
        self, mid: np.ndarray, d: np.ndarray, side: np.ndarray, margin_m: float = 0.015
    ) -> np.ndarray:
        """``mid`` shifted (as little as possible) so that the area the U sweeps, the rope's length along ``d``
        by the U's width (see reference_solution) toward ``side``, lies inside the workspace with a margin."""
        ws = WorkspaceLimits()
        width = 1.05 * self.length / (2.0 + (np.pi / 2 - 1.0))
        corners = np.array(
            [mid + al * d + ac * side for al in (-self.length / 2, self.length / 2) for ac in (0.0, width)]
        )
        shift = np.zeros(2)
        for k, (lo, hi) in enumerate((ws.x, ws.y)):
            lo, hi = lo + margin_m, hi - margin_m
            c_lo, c_hi = corners[:, k].min(), corners[:, k].max()
            if c_hi - c_lo > hi - lo:  # cannot fit: centre it
                shift[k] = (lo + hi) / 2 - (c_lo + c_hi) / 2
            elif c_lo < lo:
                shift[k] = lo - c_lo
            elif c_hi > hi:
                shift[k] = hi - c_hi
        return mid + shift

    def add_extras(self, spec: mujoco.MjSpec) -> None:
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_EULER  # the flex rope's equality needs Euler or RK4
        # MuJoCo's explicit bending elasticity caps the stiffness at this resolution and time step; the true
        # stiffness is a random fraction of that cap (a soft cotton rope).
        self.rope_young = self.rope_young_fraction * max_stable_young_pa(
            self.rope_start, ROPE_RADIUS_M, self.rope_mass, self.timestep_s
        )
        add_flex_rope(
            spec,
            "rope",
            self.rope_start,
            ROPE_RADIUS_M,
            self.rope_mass,
            self.rope_young,
            damping=0.0,
            rgba=ROPE_COLOURS[self.colour],
            friction=self.rope_friction,
            edge_damping=0.01,
        )
        # The clamped end: vertex 0 pinned where the rope enters the clamp.
        eq = spec.add_equality(type=mujoco.mjtEq.mjEQ_CONNECT, name1="rope/flex_0", objtype=mujoco.mjtObj.mjOBJ_BODY)
        eq.data[:3] = [0.0, 0.0, 0.0]
        eq.data[3:6] = list(self.rope_start[0])
        # A firm grasp: MuJoCo's soft contact cannot hold a 1 g vertex by friction at a 2 ms step (the jaws
        # squeeze through it), so a vertex between closed jaws is connected to the hand until they open.
        for i in range(self.n_vert):
            g = spec.add_equality(
                type=mujoco.mjtEq.mjEQ_CONNECT,
                name=f"rope_grasp_{i}",
                name1=f"rope/flex_{i}",
                name2="hand",
                objtype=mujoco.mjtObj.mjOBJ_BODY,
            )
            g.active = False
            g.solref = [0.01, 1.0]

    def _grasp_ids(self):
        if not hasattr(self, "_grasp_eq"):
            m = self.model
            self._grasp_eq = np.array(
                [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_EQUALITY, f"rope_grasp_{i}") for i in range(self.n_vert)]
            )
            self._vert_body = np.array(
                [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"rope/flex_{i}") for i in range(self.n_vert)]
            )
        return self._grasp_eq, self._vert_body

    def on_control(self, width_cmd_m: float) -> None:
        eqs, bodies = self._grasp_ids()
        d = self.data
        held = d.eq_active[eqs].astype(bool)
        if width_cmd_m > 2 * ROPE_RADIUS_M + 0.002:
            if held.any():
                d.eq_active[eqs] = 0
            return
        if held.any():
            return
        width = self.gripper_state().width_m
        if width > 2 * ROPE_RADIUS_M + 0.003:
            return
        hp, R = d.xpos[self.index.hand_body], d.xmat[self.index.hand_body].reshape(3, 3)
        local = (d.xpos[bodies] - hp) @ R  # vertices in the TCP frame
        jaw = JAWS["fingers"]
        inside = (
            (np.abs(local[:, 0]) < jaw.half_extents_m[0] + ROPE_RADIUS_M)
            & (np.abs(local[:, 1]) < width / 2 + ROPE_RADIUS_M)
            & (np.abs(local[:, 2] - jaw.z_center_m) < jaw.half_extents_m[2] + ROPE_RADIUS_M)
        )
        if inside.any():
            i = int(np.argmin(np.where(inside, np.linalg.norm(local[:, :2], axis=1), np.inf)))
            self.model.eq_data[eqs[i], :3] = 0.0
            self.model.eq_data[eqs[i], 3:6] = local[i]
            d.eq_active[eqs[i]] = 1

    def centerline(self) -> np.ndarray:
        return flex_rope_centerline(self.model, self.data, "rope")

    def deformable_points(self) -> dict[str, np.ndarray]:
        return {"rope": self.centerline()}

    def ground_truth(self) -> dict[str, dict]:
        out = super().ground_truth()
        out["rope"].update(
            radius_m=ROPE_RADIUS_M,
            length_m=self.length,
            mass_kg=self.rope_mass,
            young_pa=self.rope_young,
            friction=self.rope_friction,
            colour=self.colour,
            fixed_end="first point (in the clamp)",
            free_end_m=tuple(out["rope"]["points_m"][-1]),
        )
        return out

    def verdict(self) -> Verdict:
        return rope_verdict(self.centerline())

    # --- plans -------------------------------------------------------------------------------------------
    def _rope_frame(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Anchor (xy), the rope's direction and the side the U bends to, from the current centreline."""
        c = self.centerline()
        d = c[-1, :2] - c[0, :2]
        d /= np.linalg.norm(d)
        return c[0, :2], d, self.bend_side * np.array([-d[1], d[0]])

    def _grasp_end(self) -> tuple[list[Waypoint], np.ndarray, float]:
        c = self.centerline()
        end = c[-2, :2]  # centred on the vertex next to the tip
        t = c[-1, :2] - c[-3, :2]
        yaw = float(np.arctan2(t[1], t[0]))
        plan = [
            wp((*end, 0.08), 0.08, 1.0, yaw),
            wp((*end, GRASP_Z_M), 0.06, 0.8, yaw),
            wp((*end, GRASP_Z_M), HOLD_WIDTH_M, 0.5, yaw),
        ]
        return plan, end, yaw

    def _release(self, at, yaw: float) -> list[Waypoint]:
        return [
            wp((*at, GRASP_Z_M + 0.005), HOLD_WIDTH_M, 0.4, yaw),
            wp((*at, GRASP_Z_M + 0.005), 0.06, 0.4, yaw),
            wp((*at, 0.15), 0.06, 0.6, yaw),
        ]

    def reference_solution(self) -> list[Waypoint]:
        """Grasp the free end, lift it 3 cm, carry it around an arc back beside the clamp at a U's width (U depth
        from the rope's length: L = 2 d + (pi / 2 - 1) w with w = d), lower it and let go."""
        a, d, nrm = self._rope_frame()
        plan, end, yaw = self._grasp_end()
        L = float(np.sum(np.linalg.norm(np.diff(self.centerline(), axis=0), axis=1)))
        depth = L / (2.0 + (np.pi / 2 - 1.0))
        width = depth
        z = GRASP_Z_M + 0.03
        # The free end swings out and back in an arc: (along, across) in the rope frame, metres.
        pts = [
            a + al * d + ac * nrm
            for al, ac in ((0.85 * L, 0.45 * width), (depth + 0.03, width), (0.5 * depth, 1.05 * width), (0.02, width))
        ]
        plan.append(wp((*end, z), HOLD_WIDTH_M, 0.5, yaw))
        prev = end
        for p in pts:
            t = p - prev
            plan.append(wp((*p, z), HOLD_WIDTH_M, max(float(np.linalg.norm(t)) / 0.12, 0.3), yaw))
            prev = p
        return plan + self._release(prev, yaw)

    def naive_plan(self) -> list[Waypoint]:
        """Drag the free end straight sideways by a U's width: the rope ends as a shallow arc (ratio well above 2)."""
        a, d, nrm = self._rope_frame()
        plan, end, yaw = self._grasp_end()
        p = end + 0.2 * nrm
        return (
            plan
            + [wp((*end, GRASP_Z_M + 0.02), HOLD_WIDTH_M, 0.4, yaw), wp((*p, GRASP_Z_M + 0.02), HOLD_WIDTH_M, 2.0, yaw)]
            + self._release(p, yaw)
        )
