"""``TaskWorld``: a ground-truth world that a planner can only see through a camera and act on through waypoints.

The world is simulated independently of the planner (its own MuJoCo model at a finer time step, true meshes,
masses and frictions, a tracking controller that lags and overshoots like a real arm, MuJoCo flex bodies
for deformables). ``observe()`` returns only what a calibrated RGB-D camera and the robot's proprioception give;
ground truth stays behind ``ground_truth()``, which is for lab tests and benchmarks only.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from simpact.core import geometry as geo
from simpact.core.observation import Observation
from simpact.core.scene import SceneSpec
from simpact.core.types import GripperState, Pose, Waypoint
from simpact.lab.camera import add_depth_noise
from simpact.sim.mujoco.bodies import RigidBodies, read_bodies
from simpact.sim.mujoco.builder import build_spec, index_model
from simpact.sim.mujoco.gl import mujoco
from simpact.sim.mujoco.render import OffscreenRenderer
from simpact.sim.trajectory import GripperTrajectory, sample_many
from simpact.worlds.protocol import Execution, Verdict


@dataclass(frozen=True)
class TrackingGains:
    """A Cartesian tracking loop like a real arm's: second-order response with a speed limit."""

    omega_rad_s: float = 30.0  # natural frequency of the position loop
    zeta: float = 0.75  # < 1: a little overshoot
    max_speed_m_s: float = 0.6
    orientation_rate: float = 25.0  # 1/s, first-order lag of the orientation


class TaskWorld(ABC):
    """Base of the seven task worlds. Subclasses define the scene, the success check and reference plans."""

    name: ClassVar[str]
    instruction: ClassVar[str]
    timestep_s: ClassVar[float] = 0.001
    settle_s: ClassVar[float] = 1.0
    gains: ClassVar[TrackingGains] = TrackingGains()

    def __init__(self, seed: int = 0):
        self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)
        scene = self.build_scene(self.rng)
        self.scene = scene.model_copy(update={"timestep_s": self.timestep_s})
        self.camera = self.scene.cameras[0]
        spec = build_spec(self.scene)
        self.add_extras(spec)
        self.model = spec.compile()
        self.index = index_model(self.model, self.scene)
        self.data = mujoco.MjData(self.model)
        self._renderer: OffscreenRenderer | None = None
        self._noise_rng = np.random.default_rng(self.seed + 7919)
        self.reset()

    # --- to define per task ------------------------------------------------------------------------------
    @property
    @abstractmethod
    def task_objects(self) -> tuple[str, ...]:
        """Names (in the ground-truth scene) of the objects the task is about, supports and obstacles included."""

    @abstractmethod
    def build_scene(self, rng: np.random.Generator) -> SceneSpec:
        """The randomized ground-truth scene (true shapes, masses, frictions; distractors; the camera first)."""

    @abstractmethod
    def verdict(self) -> Verdict:
        """The paper's success condition measured on the current state."""

    @abstractmethod
    def reference_solution(self) -> list[Waypoint]:
        """A scripted expert's waypoints, computed from ground truth: proves the world is solvable."""

    @abstractmethod
    def naive_plan(self) -> list[Waypoint]:
        """A plausible plan that fails for the task's physical reason."""

    # --- hooks -------------------------------------------------------------------------------------------
    def add_extras(self, spec: mujoco.MjSpec) -> None:
        """Add bodies the SceneSpec cannot express (flex ropes, soft dough) to the MjSpec."""

    def on_control(self, width_cmd_m: float) -> None:
        """Called every 10 steps during execution with the commanded jaw width (e.g. to model a firm grasp)."""

    def contact_pairs(self) -> tuple[tuple[str, str], ...]:
        """Body-name pairs whose contact during execution the verdict needs."""
        return ()

    def deformable_points(self) -> dict[str, np.ndarray]:
        """Current particle or vertex positions (N, 3) of each deformable, world frame."""
        return {}

    def render_extras(self) -> dict[str, tuple[np.ndarray, float, tuple]]:
        """Extra spheres to draw in observations: name -> (centres (N, 3), radius, rgba).
        Flex bodies draw themselves."""
        return {}

    # --- state -------------------------------------------------------------------------------------------
    def reset(self) -> None:
        m, d, ix = self.model, self.data, self.index
        mujoco.mj_resetData(m, d)
        g = self.scene.gripper
        d.mocap_pos[ix.mocap], d.mocap_quat[ix.mocap] = g.start.position, g.start.quat_wxyz
        d.qpos[list(ix.finger_qpos)] = g.start_width_m / 2
        d.ctrl[list(ix.finger_act)] = g.start_width_m / 2
        mujoco.mj_forward(m, d)
        mujoco.mj_step(m, d, int(0.5 / m.opt.timestep))  # let everything come to rest
        self._contacts = {f"{a}|{b}": False for a, b in self.contact_pairs()}

    def park_hand(self, position_m: Sequence[float] = (0.2, 0.0, 0.5), settle_s: float = 1.0) -> None:
        """Move the hand to ``position_m`` (world frame, metres; the default is high over the robot's side of the
        table, clear of the lab camera's view) and let the world settle: the protocol of a setup that captures its
        planning image with the arm out of view. The hovering hand at a task's start pose can hide part of the
        table (a rope's free end, say). Lab-only, as ``ground_truth``."""
        m, d, ix = self.model, self.data, self.index
        d.mocap_pos[ix.mocap] = np.asarray(position_m, float)
        mujoco.mj_step(m, d, int(settle_s / m.opt.timestep))

    def object_pose(self, name: str) -> Pose:
        b = self.index.object_body[name]
        return Pose(position=tuple(self.data.xpos[b]), quat_wxyz=tuple(self.data.xquat[b]))

    def gripper_state(self) -> GripperState:
        d, ix = self.data, self.index
        width = float(np.clip(d.qpos[list(ix.finger_qpos)].sum(), 0.0, 0.1))
        return GripperState(
            pose=Pose(position=tuple(d.xpos[ix.hand_body]), quat_wxyz=tuple(d.xquat[ix.hand_body])),
            width_m=width,
            tool=self.scene.gripper.tool,
        )

    def ground_truth(self) -> dict[str, dict]:
        """Lab-only: true shape, size and current pose of every task object (never given to a planner)."""
        out: dict[str, dict[str, Any]] = {}
        for o in self.scene.objects:
            if o.name in self.task_objects:
                out[o.name] = {
                    "kind": "rigid",
                    "shape": o.shape,
                    "size_m": o.size_m,
                    "pose": self.object_pose(o.name),
                    "mass_kg": o.mass_kg,
                    "friction": o.friction,
                }
        for name, pts in self.deformable_points().items():
            out[name] = {"kind": "deformable", "points_m": pts}
        return out

    # --- camera ------------------------------------------------------------------------------------------
    def _render(self) -> tuple[np.ndarray, np.ndarray]:
        if self._renderer is None:
            self.model.vis.quality.offsamples = 4  # observations look like a camera, not a fast screenshot
            K = self.camera.intrinsics
            self._renderer = OffscreenRenderer(self.model, K.width, K.height, fast=False)
        rgb = self._renderer.rgb(self.data, self.camera.name, self.render_extras())
        depth = self._renderer.depth(self.data, self.camera.name)
        return rgb, depth

    def observe(self) -> Observation:
        rgb, depth = self._render()
        depth = add_depth_noise(depth, self._noise_rng)
        return Observation(
            rgb=rgb,
            depth_m=depth,
            camera=self.camera,
            instruction=self.instruction,
            gripper=self.gripper_state(),
            workspace=self.scene.workspace,
            robot_base=Pose(),
        )

    # --- acting ------------------------------------------------------------------------------------------
    def execute(self, waypoints: Sequence[Waypoint]) -> Execution:
        """Track the waypoints with the arm-like controller, let the world settle, and judge the result."""
        t0 = time.perf_counter()
        m, d, ix, g = self.model, self.data, self.index, self.gains
        dt = m.opt.timestep
        cmd_pose = Pose(position=tuple(d.mocap_pos[ix.mocap]), quat_wxyz=tuple(d.mocap_quat[ix.mocap]))
        traj = GripperTrajectory(cmd_pose, float(d.ctrl[ix.finger_act[0]] * 2), list(waypoints))
        n = int(np.ceil((traj.duration_s + self.settle_s) / dt))
        P, Q, W = sample_many(traj, (np.arange(n) + 1) * dt)
        p = d.mocap_pos[ix.mocap].copy()
        v = np.zeros(3)
        q = d.mocap_quat[ix.mocap].copy()
        pairs = self._pair_ids()
        failure = None
        bad_qacc = int(d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number)
        for k in range(n):
            a = g.omega_rad_s**2 * (P[k] - p) - 2 * g.zeta * g.omega_rad_s * v
            v = v + a * dt
            s = np.linalg.norm(v)
            if s > g.max_speed_m_s:
                v *= g.max_speed_m_s / s
            p = p + v * dt
            qk = Q[k] if np.dot(Q[k], q) >= 0 else -Q[k]
            q = q + min(1.0, g.orientation_rate * dt) * (qk - q)
            q /= np.linalg.norm(q)
            d.mocap_pos[ix.mocap] = p
            d.mocap_quat[ix.mocap] = q
            d.ctrl[ix.finger_act[0]] = d.ctrl[ix.finger_act[1]] = W[k] / 2
            if k % 10 == 0:
                self.on_control(float(W[k]))
            mujoco.mj_step(m, d)
            if pairs and d.ncon:
                self._track_contacts(pairs)
            if k % 100 == 0 and (
                not np.all(np.isfinite(d.qpos)) or d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number > bad_qacc
            ):
                # MuJoCo resets the state itself on a bad acceleration, so its warning counter is checked too.
                failure = "the ground-truth simulation diverged"
                break
        obs = self.observe()
        verdict = self.verdict() if failure is None else Verdict(False, failure, {})
        return Execution(
            observation=obs,
            verdict=verdict,
            seconds=time.perf_counter() - t0,
            sim_time_s=n * dt,
            contacts=dict(self._contacts),
            failure=failure,
        )

    def _pair_ids(self):
        out = []
        for a, b in self.contact_pairs():
            ia = {self.index.object_body[a]} if a in self.index.object_body else set()
            ib = {self.index.object_body[b]} if b in self.index.object_body else set()
            out.append((f"{a}|{b}", ia, ib))
        return out

    def _track_contacts(self, pairs) -> None:
        gb = self.model.geom_bodyid
        b1 = gb[self.data.contact.geom1[: self.data.ncon]]
        b2 = gb[self.data.contact.geom2[: self.data.ncon]]
        for key, ia, ib in pairs:
            if not self._contacts[key]:
                self._contacts[key] = any((x in ia and y in ib) or (x in ib and y in ia) for x, y in zip(b1, b2))

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class RigidTaskWorld(TaskWorld):
    """A task world whose success condition reads rigid bodies only. ``verdict_on`` judges any such state, the
    world's own (``verdict``) or one simulated by the planner, so the condition never reads a live model."""

    @abstractmethod
    def verdict_on(self, bodies: RigidBodies, scene: SceneSpec) -> Verdict:
        """The success condition on ``bodies`` (world frame, the lab's object names) for objects shaped as
        ``scene`` gives them (sizes, start poses)."""

    def verdict(self) -> Verdict:
        return self.verdict_on(self.rigid_bodies(), self.scene)

    def rigid_bodies(self) -> RigidBodies:
        """Every object's pose and speeds now (world frame), the contacts now, and those tracked over the last
        execution (``contact_pairs``)."""
        return read_bodies(self.model, self.data, self.index, self._contacts)


def tilt_deg(pose: Pose) -> float:
    return float(np.degrees(geo.tilt_angle(pose.q)))
