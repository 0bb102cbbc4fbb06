"""Sweeping: "Sweep the coffee beans into the purple box."

Ground truth: 30-60 coffee beans, small flat rigid MuJoCo bodies that slide rather than roll, lie in a loose pile
before a purple dustpan (a floor plate with walls on three sides, and on the fourth an entry ramp and two flaring
wings), so that a sweep with the closed "paddle" tool as a broom is physically possible (dimensions in
docs/lab_deformable.md). Success makes the paper's "all beans are in the box" measurable: at least 95 % of the bean
centres inside the box's inner footprint and under its walls' top (``fraction_inside_box``), because the odd bean
squirts out of a jammed heap, as from a person's sweep, and a camera-based judge cannot resolve single beans. The
verdict reports the fraction and the count left out.
"""

from __future__ import annotations

import numpy as np

from simpact.core.scene import GripperSpec, SceneSpec
from simpact.core.types import Pose, Waypoint
from simpact.lab.camera import tripod_camera
from simpact.lab.tasks._common import distractors, down_quat, wp
from simpact.lab.verdict import Verdict
from simpact.lab.world import TaskWorld
from simpact.sim.measures.particles import fraction_inside_box
from simpact.sim.mujoco.gl import mujoco

FLOOR_T_M = 0.003  # floor plate thickness
WALL_T_M = 0.005
RAMP_LEN_M = 0.03
WING_LEN_M = 0.08  # flared guide walls at the mouth, like a dustpan's
WING_ANGLE_RAD = np.radians(25.0)
WING_H_M = 0.02
BEAN_HALF_M = (0.005, 0.0037, 0.0028)  # ellipsoid semi-axes: 10 x 7.4 x 5.6 mm, flat like a roasted bean
SUCCESS_FRACTION = 0.95  # the paper's "all", less the odd stray bean: see the module docstring
PURPLE = (0.5, 0.2, 0.65, 1.0)
PADDLE_BOTTOM_BELOW_TCP_M = 0.01  # paddle jaws reach 1 cm beyond the TCP (gripper_geometry.JAWS["paddle"])


def sweep_verdict(
    bean_points_m: np.ndarray,
    box_center_xy,
    box_yaw_rad: float,
    box_depth_m: float,
    box_width_m: float,
    wall_h_m: float,
) -> Verdict:
    """The sweeping success check on bean centres (N, 3), world metres, for a box of the given pose and size."""
    frac = fraction_inside_box(
        bean_points_m,
        box_center_xy,
        (box_depth_m, box_width_m),
        box_yaw_rad,
        wall_h_m,
        wall_thickness_m=WALL_T_M,
        z_margin_m=0.0,
    )
    n = len(bean_points_m)
    out = int(round(n * (1.0 - frac)))
    metrics = {"fraction_inside": frac, "beans_outside": out, "beans": n}
    if frac >= SUCCESS_FRACTION:
        what = f"all {n} beans are" if out == 0 else f"{n - out} of {n} beans ({frac:.0%}) are"
        return Verdict(True, f"{what} in the purple box", metrics)
    return Verdict(
        False, f"{out} of {n} beans are outside the purple box ({frac:.0%} in, {SUCCESS_FRACTION:.0%} needed)", metrics
    )


def _heap(rng: np.random.Generator, n: int, center_xy) -> tuple[np.ndarray, np.ndarray]:
    """Start poses (n, 3) and (n, 4) of ``n`` beans heaped around ``center_xy``: a bottom layer on a jittered hex
    grid (about 11 mm pitch), the rest on top of it, every bean flat (its short axis vertical)."""
    pitch = 0.0115
    cells = [(i * pitch + (j % 2) * pitch / 2, j * pitch * np.sqrt(3) / 2) for j in range(-6, 7) for i in range(-6, 7)]
    grid = np.array(sorted(cells, key=lambda g: np.hypot(*g)))
    n0 = int(np.ceil(n * 0.65))
    xy = np.vstack([grid[:n0], grid[: n - n0] + pitch * np.array([0.5, np.sqrt(3) / 6])])
    xy = xy + rng.uniform(-0.0015, 0.0015, xy.shape)
    z = np.r_[np.full(n0, BEAN_HALF_M[2] + 0.001), np.full(n - n0, 3 * BEAN_HALF_M[2] + 0.002)]
    yaw = rng.uniform(0, np.pi, n)
    quat = np.column_stack([np.cos(yaw / 2), np.zeros(n), np.zeros(n), np.sin(yaw / 2)])
    return np.column_stack([np.asarray(center_xy) + xy, z]), quat


class Sweeping(TaskWorld):
    name = "sweeping"
    instruction = "Sweep the coffee beans into the purple box."
    timestep_s = 0.002
    settle_s = 0.8

    @property
    def task_objects(self) -> tuple[str, ...]:
        return ("purple_box", "coffee_beans")

    def build_scene(self, rng: np.random.Generator) -> SceneSpec:
        self.n_beans = int(rng.integers(30, 61))
        self.pile_xy = np.array([rng.uniform(0.36, 0.46), rng.uniform(-0.12, 0.12)])
        # Bean starting poses: a loose heap of two layers on a jittered hexagonal grid, lying flat with random yaw,
        # dropped from 1 mm so that nothing bounces away.
        self.bean_start, self.bean_quat = _heap(rng, self.n_beans, self.pile_xy)
        self.pile_radius = float(np.max(np.linalg.norm(self.bean_start[:, :2] - self.pile_xy, axis=1)))
        self.sweep_yaw = float(rng.uniform(-1.0, 1.0))  # direction from the pile to the box, world yaw
        self.box_w = float(rng.uniform(0.12, 0.18))
        self.box_d = float(rng.uniform(0.11, 0.15))
        self.box_h = float(rng.uniform(0.03, 0.04))
        gap = float(rng.uniform(0.04, 0.07))  # pile edge to ramp foot
        u = np.array([np.cos(self.sweep_yaw), np.sin(self.sweep_yaw)])
        self.entry_xy = self.pile_xy + (self.pile_radius + gap + RAMP_LEN_M) * u
        self.box_xy = self.entry_xy + self.box_d / 2 * u
        self.box_mass = float(rng.uniform(0.3, 0.6))
        self.bean_mass = float(rng.uniform(1.0e-4, 2.0e-4))
        self.bean_friction = float(rng.uniform(0.4, 0.7))
        shade = rng.uniform(0.75, 1.0)
        self.bean_rgba = (0.30 * shade, 0.17 * shade, 0.08 * shade, 1.0)
        # Keep distractors off the pile, the box and the corridor between them.
        occupied = [
            (*self.pile_xy, self.pile_radius + 0.05),
            (*self.box_xy, np.hypot(self.box_w, self.box_d) / 2),
            (*(0.5 * (self.pile_xy + self.box_xy)), 0.08),
        ]
        objs = distractors(rng, occupied, x_range=(0.3, 0.72), y_range=(-0.3, 0.3))
        start = (*(self.pile_xy - 0.08 * u), 0.25)
        grip = GripperSpec(
            start=Pose(position=start, quat_wxyz=self._quat()), start_width_m=0.0, tool="paddle", finger_friction=0.5
        )  # a smooth plastic paddle
        return SceneSpec(objects=tuple(objs), gripper=grip, cameras=(tripod_camera(rng),))

    def _quat(self):
        # The paddle spans the gripper x axis; its face normal (gripper y) must point along the sweep.
        return down_quat(self.sweep_yaw + np.pi / 2)

    # --- extras: the dustpan and the beans -----------------------------------------------------------------
    def add_extras(self, spec: mujoco.MjSpec) -> None:
        # Nothing is grasped here, so the cheaper pyramidal cone and explicit Euler do (about 1.5x faster with
        # 50 beans than the default elliptic cone and implicitfast).
        spec.option.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
        spec.option.impratio = 1.0
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_EULER
        L, W, H = self.box_d, self.box_w, self.box_h
        c, s = np.cos(self.sweep_yaw / 2), np.sin(self.sweep_yaw / 2)
        box = spec.worldbody.add_body(name="purple_box", pos=[*self.box_xy, 0.0], quat=[c, 0, 0, s])
        box.add_freejoint(name="purple_box_free")
        parts = [  # (half sizes, centre) in the box frame: +x points from the open side to the back wall
            ((L / 2, W / 2, FLOOR_T_M / 2), (0, 0, FLOOR_T_M / 2)),
            ((WALL_T_M / 2, W / 2, H / 2), (L / 2 - WALL_T_M / 2, 0, H / 2)),
            ((L / 2, WALL_T_M / 2, H / 2), (0, W / 2 - WALL_T_M / 2, H / 2)),
            ((L / 2, WALL_T_M / 2, H / 2), (0, -W / 2 + WALL_T_M / 2, H / 2)),
        ]
        vol = [8 * np.prod(h) for h, _ in parts]
        for i, (h, p) in enumerate(parts):
            g = box.add_geom(
                name=f"purple_box_g{i}",
                type=mujoco.mjtGeom.mjGEOM_BOX,
                size=list(h),
                pos=list(p),
                rgba=list(PURPLE),
                mass=self.box_mass * vol[i] / sum(vol),
            )
            g.friction = [0.6, 0.005, 0.0001]
        # The ramp: a thin plate tilted so its top runs from the table to the floor's top edge.
        slope = np.arctan2(FLOOR_T_M, RAMP_LEN_M)
        t = 0.002
        cx = -L / 2 - RAMP_LEN_M / 2
        ramp = box.add_geom(
            name="purple_box_ramp",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[RAMP_LEN_M / 2 / np.cos(slope), W / 2, t / 2],
            pos=[cx, 0, FLOOR_T_M / 2 - t / 2 * np.cos(slope)],
            quat=[np.cos(-slope / 2), 0, np.sin(-slope / 2), 0],
            rgba=list(PURPLE),
            mass=0.01,
        )
        ramp.friction = [0.5, 0.005, 0.0001]
        for k, sgn in enumerate((1.0, -1.0)):
            a = np.pi - sgn * WING_ANGLE_RAD  # pointing back toward the pile and out to the side
            cx, cy = -L / 2 + WING_LEN_M / 2 * np.cos(a), sgn * (W / 2 - WALL_T_M / 2) + WING_LEN_M / 2 * np.sin(a)
            wing = box.add_geom(
                name=f"purple_box_wing{k}",
                type=mujoco.mjtGeom.mjGEOM_BOX,
                size=[WING_LEN_M / 2, WALL_T_M / 2, WING_H_M / 2],
                pos=[cx, cy, WING_H_M / 2],
                quat=[np.cos(a / 2), 0, 0, np.sin(a / 2)],
                rgba=list(PURPLE),
                mass=0.01,
            )
            wing.friction = [0.5, 0.005, 0.0001]
        for i in range(self.n_beans):
            b = spec.worldbody.add_body(name=f"bean_{i}", pos=list(self.bean_start[i]), quat=list(self.bean_quat[i]))
            b.add_freejoint(name=f"bean_{i}_free")
            g = b.add_geom(
                name=f"bean_{i}_g",
                type=mujoco.mjtGeom.mjGEOM_ELLIPSOID,
                size=list(BEAN_HALF_M),
                rgba=list(self.bean_rgba),
                mass=self.bean_mass,
            )
            g.friction = [self.bean_friction, 0.005, 0.0001]
            g.condim = 3
            g.solref = [0.005, 1.0]  # stiffer than the default: a 0.15 g bean under the paddle must not sink in

    def _bean_bodies(self) -> np.ndarray:
        if not hasattr(self, "_bean_ids"):
            self._bean_ids = np.array(
                [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, f"bean_{i}") for i in range(self.n_beans)]
            )
        return self._bean_ids

    def deformable_points(self) -> dict[str, np.ndarray]:
        return {"coffee_beans": np.array(self.data.xpos[self._bean_bodies()])}

    def box_frame(self) -> tuple[np.ndarray, float]:
        """The box's current centre (xy, world m) and yaw (rad): it is free and may be nudged."""
        b = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "purple_box")
        R = self.data.xmat[b].reshape(3, 3)
        return np.array(self.data.xpos[b][:2]), float(np.arctan2(R[1, 0], R[0, 0]))

    def ground_truth(self) -> dict[str, dict]:
        out = super().ground_truth()
        xy, yaw = self.box_frame()
        out["purple_box"] = {
            "kind": "rigid",
            "shape": "dustpan",
            "size_m": (self.box_d, self.box_w, self.box_h),
            "center_xy_m": tuple(xy),
            "yaw_rad": yaw,
            "ramp_length_m": RAMP_LEN_M,
            "mass_kg": self.box_mass,
        }
        # The heap's body extents and the beans' solid volume: the centres alone span one bean less than the heap.
        ids = self._bean_bodies()
        R = np.asarray(self.data.xmat[ids]).reshape(-1, 3, 3)
        half = np.sqrt(np.einsum("nij,j->ni", R**2, np.square(BEAN_HALF_M)))  # (n, 3) world half extents
        c = np.asarray(self.data.xpos[ids])
        out["coffee_beans"]["extent_m"] = tuple(float(v) for v in (c + half).max(0) - (c - half).min(0))
        out["coffee_beans"]["volume_m3"] = float(self.n_beans * 4 / 3 * np.pi * np.prod(BEAN_HALF_M))
        out["coffee_beans"]["mass_kg_each"] = self.bean_mass
        out["coffee_beans"]["friction"] = self.bean_friction
        return out

    def verdict(self) -> Verdict:
        xy, yaw = self.box_frame()
        return sweep_verdict(self.deformable_points()["coffee_beans"], xy, yaw, self.box_d, self.box_w, self.box_h)

    # --- plans -------------------------------------------------------------------------------------------
    def _axes(self) -> tuple[np.ndarray, np.ndarray]:
        u = np.array([np.cos(self.sweep_yaw), np.sin(self.sweep_yaw)])
        return u, np.array([-u[1], u[0]])

    def _stroke(self, a0, a1, z_low: float = 0.0015, into_box: bool = False, speed_m_s: float = 0.2) -> list[Waypoint]:
        """One broom stroke between two points given as (along, across) metres in the pile frame (along = the
        direction to the box), paddle bottom ``z_low`` above the table or the box floor, its face toward the box;
        ``into_box`` follows the ramp up onto the floor."""
        u, n = self._axes()
        yaw = self.sweep_yaw + np.pi / 2
        z = z_low + PADDLE_BOTTOM_BELOW_TCP_M

        def at(a, dz=0.0, dur=0.3):
            return wp((*(self.pile_xy + a[0] * u + a[1] * n), z + dz), 0.0, dur, yaw)

        def leg(a, b, dz=0.0):
            return at(b, dz, max(float(np.hypot(b[0] - a[0], b[1] - a[1])) / speed_m_s, 0.15))

        out = [at(a0, 0.04, 0.45), at(a0)]
        if into_box:
            foot = self._reach() - self.box_d / 2 - RAMP_LEN_M - 0.012  # the paddle's face is 8 mm ahead of the TCP
            top = (foot + RAMP_LEN_M, a1[1])
            out += [leg(a0, (foot, a1[1])), leg((foot, a1[1]), top, FLOOR_T_M), leg(top, a1, FLOOR_T_M)]
        else:
            out.append(leg(a0, a1))
        # Back off 1 cm before lifting: a paddle lifted straight out of a jammed heap drags beans up and flings them.
        d = np.subtract(a1, a0) / max(float(np.hypot(*np.subtract(a1, a0))), 1e-9)
        off = (a1[0] - 0.01 * d[0], a1[1] - 0.01 * d[1])
        dz = FLOOR_T_M if into_box else 0.0
        return out + [at(off, dz, 0.2), at(off, 0.04 + dz, 0.25)]

    def _flank(self, sgn: float, deep: float, back: float) -> list[Waypoint]:
        """A stroke from ``back`` behind the pile centre straight to one wing's tip, along its inside, the paddle's
        outer end 3 mm from it, then up the ramp along the side wall and deep into the box: it brings in the beans
        the wing funnelled toward the mouth's corner."""
        u, n = self._axes()
        yaw = self.sweep_yaw + np.pi / 2
        z = 0.0015 + PADDLE_BOTTOM_BELOW_TCP_M
        L, W, R = self.box_d, self.box_w, self._reach()
        half = 0.04 + 0.003  # paddle half-width plus clearance

        def wing_y(lx):  # the wing's inner face, box frame
            return W / 2 - WALL_T_M + max(-L / 2 - lx, 0.0) * np.tan(WING_ANGLE_RAD)

        tip = -L / 2 - WING_LEN_M * np.cos(WING_ANGLE_RAD) - 0.02
        pts = [(self.pile_xy - back * u + sgn * (wing_y(tip) - half) * n, z)]
        for lx, dz in (
            (-L / 2 - WING_LEN_M * np.cos(WING_ANGLE_RAD) - 0.02, 0.0),
            (-L / 2 - RAMP_LEN_M - 0.012, 0.0),
            (-L / 2 - 0.004, FLOOR_T_M),
            (deep - R, FLOOR_T_M),
        ):
            y = sgn * (wing_y(lx + 0.008) - half)
            pts.append((self.pile_xy + (R + lx) * u + y * n, z + dz))
        out = [wp((*pts[0][0], z + 0.04), 0.0, 0.45, yaw), wp((*pts[0][0], z), 0.0, 0.3, yaw)]
        for (a, _), (b, zb) in zip(pts[:-1], pts[1:], strict=True):
            out.append(wp((*b, zb), 0.0, max(float(np.linalg.norm(b - a)) / 0.2, 0.15), yaw))
        back = pts[-1][0] - 0.01 * u
        return out + [wp((*back, z + FLOOR_T_M), 0.0, 0.2, yaw), wp((*back, z + 0.04), 0.0, 0.25, yaw)]

    def _reach(self) -> float:
        u, _ = self._axes()
        return float(np.dot(self.box_xy - self.pile_xy, u))

    def reference_solution(self) -> list[Waypoint]:
        """Sweep as with a broom (the closed paddle 1.5 mm above the table, backing off before each lift): a push
        from behind the heap (read from ground truth) up the ramp deep into the box; one stroke along the inside of
        each wing, which brings in what spilled past the paddle's ends and the wings funnelled to the mouth's
        corners; a last, longer centre push that collects stragglers left behind."""
        u, _ = self._axes()
        along = (self.deformable_points()["coffee_beans"][:, :2] - self.pile_xy) @ u
        deep = self._reach() + self.box_d / 2 - WALL_T_M - 0.025
        back = float(max(-along.min(), 0.0)) + 0.03
        plan = self._stroke((-back, 0.0), (deep, 0.0), into_box=True)
        for sgn in (1.0, -1.0):
            plan += self._flank(sgn, deep, back - 0.01)
        plan += self._stroke((-back - 0.02, 0.0), (deep, 0.0), into_box=True)
        return plan + [wp((*(self.pile_xy - 0.1 * u), 0.3), 0.0, 0.6, self.sweep_yaw + np.pi / 2)]

    def naive_plan(self) -> list[Waypoint]:
        """A single short push of the pile toward the box that stops at the ramp: the beans stay outside."""
        u, _ = self._axes()
        stop = self._reach() - self.box_d / 2 - RAMP_LEN_M - 0.03
        return self._stroke((-self.pile_radius - 0.03, 0.0), (stop, 0.0)) + [
            wp((*(self.pile_xy - 0.1 * u), 0.3), 0.0, 0.6, self.sweep_yaw + np.pi / 2)
        ]
