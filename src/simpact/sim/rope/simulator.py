"""``RopeSimulator``: the planner's projective-dynamics rope behind the ``Simulator`` protocol.

A rollout drives the gripper along its waypoints and advances the rope one ``dt_s`` step at a time (``step.py``:
grasp, the friction solve, the stick or slip of particles pressed under a resting object, collisions), checking
for divergence, recording snapshots at the waypoints. Coulomb friction with the table is part of the solve and
warm-starts from the previous step, so it is part of ``RopeState`` (docs/rope.md, "Friction"). A rigid object
resting on the rope holds it through weight and friction, whatever it is called and whether or not it is
``fixed``; rigid objects never move. Frames: world, z up, table top z = 0; quaternions (w, x, y, z).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from simpact.core.scene import SceneSpec
from simpact.core.types import Pose, Waypoint
from simpact.errors import ConfigError
from simpact.sim.protocol import ObjectSnapshot, RecordOptions, Rollout, Snapshot, deformable_snapshot
from simpact.sim.rope.config import RopeConfig
from simpact.sim.rope.model import RopeModel
from simpact.sim.rope.step import GripperPose, RopeStepper, StepState, Touches
from simpact.sim.trajectory import GripperTrajectory


@dataclass(frozen=True, eq=False)
class RopeState:
    """Picklable rope state: all ropes' particles stacked in scene order, plus the gripper and grasp."""

    x_m: np.ndarray  # (N, 3) positions, world
    v_m_s: np.ndarray  # (N, 3) velocities, world
    attached: np.ndarray  # (N,) bool: particle held by the gripper
    offsets_tcp_m: np.ndarray  # (N, 3) held particles' positions in the TCP frame
    time_s: float
    gripper_pos_m: np.ndarray  # (3,)
    gripper_quat_wxyz: np.ndarray  # (4,)
    gripper_width_m: float
    # (N, 3) per particle touching the table: the friction force (x, y) of the last step and its bound (z), N.
    table_force_n: np.ndarray | None = None  # None: none yet (a rope just placed)
    stuck: np.ndarray | None = None  # (N,) bool: under a resting object and in static friction (None: derive)


class RopeSimulator:
    """Projective-dynamics rope simulator for scenes whose deformables are ``solver="pd"`` ropes."""

    name = "pd_rope"

    def __init__(self, scene: SceneSpec, config: RopeConfig | None = None):
        ropes = tuple(d for d in scene.deformables if d.solver == "pd")
        if not ropes:
            raise ConfigError(
                "RopeSimulator needs a deformable with solver='pd'; this scene has "
                f"{[d.name for d in scene.deformables]} (use the MPM simulator for solver='mpm')"
            )
        self.scene = scene
        config = config if config is not None else RopeConfig()
        self.config = config
        self.model = RopeModel.from_deformables(ropes, config.stretch_scale, config.bending_scale, config.damping_per_s)
        self.rgba = {r.name: r.rgba for r in ropes}
        self.tool = scene.gripper.tool
        self.gravity = np.array(config.gravity_m_s2 if config.gravity_m_s2 is not None else scene.gravity_m_s2, float)
        self._stepper = RopeStepper(self.model, scene, config, self.gravity)
        self._active_edge = self.model.w_stretch > 0
        t = scene.table
        lo = np.array([t.center_xy_m[0] - t.size_xy_m[0] / 2, t.center_xy_m[1] - t.size_xy_m[1] / 2, -0.5])
        hi = np.array([t.center_xy_m[0] + t.size_xy_m[0] / 2, t.center_xy_m[1] + t.size_xy_m[1] / 2, 1.0])
        self._domain = (lo - config.domain_margin_m, hi + config.domain_margin_m)
        self._renderer: Any = None  # a SceneRenderer, built on the first screenshot
        self._renderer_size: tuple[int, int] | None = None

    # --- protocol -------------------------------------------------------------------------------------
    def initial_state(self) -> RopeState:
        n = self.model.n
        g = self.scene.gripper
        return RopeState(
            x_m=self.model.x0_m.copy(),
            v_m_s=np.zeros((n, 3)),
            attached=np.zeros(n, bool),
            offsets_tcp_m=np.zeros((n, 3)),
            time_s=0.0,
            gripper_pos_m=g.start.p,
            gripper_quat_wxyz=g.start.q,
            gripper_width_m=float(g.start_width_m),
            table_force_n=np.zeros((n, 3)),
            stuck=self._stepper.pressed(self.model.x0_m),
        )

    def rollout(self, state: RopeState, waypoints: Sequence[Waypoint], record: RecordOptions | None = None) -> Rollout:
        """Drive the gripper through ``waypoints`` from ``state``; divergence gives ``ok=False``, never raises."""
        wall0 = time.perf_counter()
        record = record if record is not None else RecordOptions()
        cfg, h = self.config, self.config.dt_s
        waypoints = tuple(waypoints)
        traj = GripperTrajectory(
            Pose(position=tuple(state.gripper_pos_m), quat_wxyz=tuple(state.gripper_quat_wxyz)),
            state.gripper_width_m,
            waypoints,
        )
        n_steps = [max(1, int(round(w.duration_s / h))) for w in waypoints]
        ends = np.cumsum(n_steps) if waypoints else np.zeros(0, int)
        settle = int(round(cfg.settle_s / h))
        total = (int(ends[-1]) if len(ends) else 0) + settle
        frame_every = (
            max(1, int(round(record.frames_every_s / h))) if (record.frames_every_s and record.screenshots) else 0
        )

        attached = state.attached.copy()
        stuck = state.stuck.copy() if state.stuck is not None else self._stepper.pressed(state.x_m)
        s = StepState(
            x_m=state.x_m.copy(),
            v_m_s=state.v_m_s.copy(),
            attached=attached,
            offsets_tcp_m=state.offsets_tcp_m.copy(),
            table_force_n=state.table_force_n.copy() if state.table_force_n is not None else np.zeros_like(state.x_m),
            stuck=stuck & ~attached,
            gripper=GripperPose(state.gripper_pos_m.copy(), state.gripper_quat_wxyz.copy(), state.gripper_width_m),
        )
        t0 = state.time_s
        initial = self._snapshot(-1, t0, s, record)
        snaps: list[Snapshot] = []
        frames: list[np.ndarray] = []
        traj_rows: list[np.ndarray] = []
        touched: dict[str, bool] = {}
        good, good_k = s, 0  # the last state that passed the divergence check (steps never write into a state)
        failure = None
        wp_i = 0
        for k in range(1, total + 1):
            t_rel = k * h
            s = self._step(s, GripperPose(*traj.sample(min(t_rel, traj.duration_s))), touched, record)
            boundary = wp_i < len(ends) and k == ends[wp_i] + (settle if wp_i == len(ends) - 1 else 0)
            if k % cfg.check_every == 0 or boundary or k == total:
                failure = self._diverged(s.x_m, s.v_m_s)
                if failure is not None:
                    failure = f"{failure} at t={t0 + t_rel:.3f} s (waypoint {wp_i})"
                    break
                good, good_k = s, k
            if record.trajectory and k % record.trajectory_every == 0:
                traj_rows.append(np.concatenate([s.x_m.ravel(), s.v_m_s.ravel()]))
            if frame_every and k % frame_every == 0:
                frames.append(self._render(s, record))
            if boundary:
                snaps.append(self._snapshot(wp_i, t0 + t_rel, s, record))
                wp_i += 1
        g = good.gripper
        final_state = RopeState(
            x_m=good.x_m, v_m_s=good.v_m_s, attached=good.attached, offsets_tcp_m=good.offsets_tcp_m,
            time_s=t0 + good_k * h, gripper_pos_m=g.pos_m, gripper_quat_wxyz=g.quat_wxyz,
            gripper_width_m=float(g.width_m), table_force_n=good.table_force_n, stuck=good.stuck,
        )  # fmt: skip
        return Rollout(
            ok=failure is None,
            waypoints=waypoints,
            snapshots=tuple(snaps),
            initial=initial,
            failure=failure,
            final_state=final_state,
            contacts={key: val for key, val in touched.items()},
            trajectory=np.array(traj_rows) if traj_rows else None,
            frames=tuple(frames),
            sim_time_s=good_k * h,
            wall_time_s=time.perf_counter() - wall0,
            solver=self.name,
        )

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # --- queries ---------------------------------------------------------------------------------------
    def rope_points(self, state: RopeState, name: str) -> np.ndarray:
        """The ordered centreline (n, 3) of rope ``name`` in ``state``."""
        if name not in self.model.names:
            raise ConfigError(f"no pd rope named '{name}'; the ropes are {list(self.model.names)}")
        return state.x_m[self.model.slices[self.model.names.index(name)]].copy()

    def energy(self, state: RopeState) -> dict[str, float]:
        """Kinetic, gravitational (relative to z = 0) and elastic energy of ``state`` in joules."""
        m = self.model.mass_kg
        kin = 0.5 * float(np.sum(m * np.einsum("ij,ij->i", state.v_m_s, state.v_m_s)))
        grav = -float(np.sum(m * (state.x_m @ self.gravity)))
        ela = self.model.elastic_energy_j(state.x_m)
        return {"kinetic_j": kin, "gravity_j": grav, "elastic_j": ela, "total_j": kin + grav + ela}

    def with_state(self, state: RopeState, x_m: np.ndarray | None = None, v_m_s: np.ndarray | None = None) -> RopeState:
        """A copy of ``state`` with positions and/or velocities replaced (for tests and perception updates); the
        contact state is derived afresh from them when either is given."""
        if x_m is None and v_m_s is None:
            return replace(state, x_m=state.x_m.copy(), v_m_s=state.v_m_s.copy())
        return replace(
            state,
            x_m=state.x_m.copy() if x_m is None else np.array(x_m, float),
            v_m_s=state.v_m_s.copy() if v_m_s is None else np.array(v_m_s, float),
            table_force_n=None,
            stuck=None,
        )

    # --- one step --------------------------------------------------------------------------------------
    def _step(self, s: StepState, gripper: GripperPose, touched: dict[str, bool], record: RecordOptions) -> StepState:
        """One solver step from ``s`` with the gripper moving to ``gripper``; notes the contacts ``record`` asks for."""
        s, touches = self._stepper.step(s, gripper)
        if record.contact_pairs:
            self._note_contacts(touched, record, touches)
        return s

    def _note_contacts(self, touched: dict[str, bool], record: RecordOptions, touches: Touches) -> None:
        """Marks each of ``record``'s contact pairs that this step's ``touches`` show as touched (once true, kept)."""
        for a, b in record.contact_pairs:
            key = f"{a}|{b}"
            if touched.get(key):
                continue
            for name, sl in zip(self.model.names, self.model.slices, strict=True):
                other = b if a == name else a if b == name else ("*" if "*" in (a, b) else None)
                if other is None:
                    continue
                hit = False
                if other in ("table", "*"):
                    hit |= bool(touches.table[sl].any())
                if other in ("gripper", "*"):
                    hit |= bool(touches.held[sl].any()) or (touches.jaws is not None and bool(touches.jaws[sl].any()))
                if hit:
                    touched[key] = True
            touched.setdefault(key, False)

    def _diverged(self, x: np.ndarray, v: np.ndarray) -> str | None:
        cfg = self.config
        if not (np.isfinite(x).all() and np.isfinite(v).all()):
            return "rope state became NaN/Inf"
        speed = float(np.sqrt(np.max(np.einsum("ij,ij->i", v, v))))
        if speed > cfg.max_speed_m_s:
            return f"a rope particle moves at {speed:.1f} m/s (limit {cfg.max_speed_m_s} m/s)"
        lo, hi = self._domain
        if np.any(x < lo) or np.any(x > hi):
            return "a rope particle left the simulation domain"
        e = np.linalg.norm(np.diff(x, axis=0), axis=1)[self._active_edge]
        ratio = float(np.max(e / self.model.rest_len_m[self._active_edge])) if len(e) else 1.0
        if ratio > cfg.max_stretch_ratio:
            return f"a rope edge stretched to {ratio:.2f}x its rest length (limit {cfg.max_stretch_ratio}x)"
        return None

    # --- snapshots and pictures ------------------------------------------------------------------------
    def _snapshot(self, i: int, t_s: float, s: StepState, record: RecordOptions) -> Snapshot:
        x, g = s.x_m, s.gripper
        objects: dict[str, ObjectSnapshot] = {}
        for name, sl in zip(self.model.names, self.model.slices, strict=True):
            objects[name] = deformable_snapshot(x[sl], voxel_m=self.config.voxel_m, ordered=True)
        for o in self.scene.objects:  # the rope solver treats rigid objects as static
            objects[o.name] = ObjectSnapshot(kind="rigid", position_m=o.pose.p, quat_wxyz=o.pose.q)
        shot = self._render(s, record) if record.screenshots else None
        return Snapshot(
            waypoint_index=i,
            time_s=float(t_s),
            gripper_position_m=np.array(g.pos_m, float),
            gripper_quat_wxyz=np.array(g.quat_wxyz, float),
            gripper_width_m=float(g.width_m),
            objects=objects,
            screenshot=shot,
        )

    def _render(self, s: StepState, record: RecordOptions) -> np.ndarray:
        from simpact.sim.mujoco.render import SceneRenderer  # lazy: pulls in MuJoCo's GL context

        size = (record.width, record.height)
        if self._renderer is None or self._renderer_size != size:
            self.close()
            self._renderer = SceneRenderer(self.scene, width=record.width, height=record.height)
            self._renderer_size = size
        parts = {n: s.x_m[sl] for n, sl in zip(self.model.names, self.model.slices, strict=True)}
        radii = {
            n: float(self.model.radius_m[sl][0]) for n, sl in zip(self.model.names, self.model.slices, strict=True)
        }
        poses = {o.name: (o.pose.p, o.pose.q) for o in self.scene.objects}
        g = s.gripper
        return self._renderer.render(
            g.pos_m,
            g.quat_wxyz,
            g.width_m,
            camera=record.camera,
            object_poses=poses,
            particles=parts,
            particle_radius_m=radii,
        )

    def __getstate__(self):
        d = self.__dict__.copy()
        d["_renderer"], d["_renderer_size"] = None, None
        return d
