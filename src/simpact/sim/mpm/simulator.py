"""``MPMSimulator``: the Simulator protocol over the MLS-MPM solver (Warp, or the numpy reference).

The gripper follows the shared ``GripperTrajectory``; its jaws (``gripper_geometry``) are moving kinematic
colliders whose velocity comes from the trajectory, updated once per frame of ``substeps_per_frame``.
Rigid scene objects are static colliders and the table plane z = 0 is a friction boundary. A frame in which the
material was at rest and no moving collider can reach it is skipped (``MPMConfig.sleep_speed_m_s``); each
rollout leaves a ``RolloutProfile`` of where its time went in ``last_profile``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from simpact.core import geometry as geo
from simpact.core.scene import SceneSpec
from simpact.core.types import Pose, Waypoint
from simpact.errors import SimulationError
from simpact.sim import gripper_geometry as gg
from simpact.sim.mpm.config import MPMConfig
from simpact.sim.mpm.numpy_reference import NumpyMPM, ToolFrame
from simpact.sim.mpm.problem import Box, Problem, build_problem, make_grid, tool_boxes
from simpact.sim.protocol import ObjectSnapshot, RecordOptions, Rollout, Snapshot, deformable_snapshot
from simpact.sim.trajectory import GripperTrajectory

CONTACT_EVERY_FRAMES = 2  # contact checks every this many frames (of substeps_per_frame substeps)
# A collider acts on a particle only through the grid: on nodes within a quarter cell of it (thin plates
# count at least a cell thick), which reach particles up to 1.5 cells away: 2.25 cells, rounded up.
SLEEP_REACH_CELLS = 2.5


@dataclass
class RolloutProfile:
    """Where one rollout's wall time went (seconds), and how many substeps it simulated or slept through.

    setup: the grid and the solver's arrays; tool: the moving colliders' poses each frame; solver: the
    substeps (Warp or numpy, synchronized once a frame); readback: particle states copied back; contacts;
    keypoints (the snapshots' downsampled particles); screenshots (rendering).
    """

    seconds: dict[str, float] = field(
        default_factory=lambda: dict.fromkeys(
            ("setup", "tool", "solver", "readback", "contacts", "keypoints", "screenshots"), 0.0
        )
    )
    substeps: int = 0
    asleep_substeps: int = 0

    def add(self, key: str, since: float) -> None:
        self.seconds[key] += time.perf_counter() - since


def _all_apart(c0: np.ndarray, c1: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> bool:
    """Every box, swept from corners ``c0`` to ``c1`` ((K, 8, 3) each), lies outside the box [lo, hi]."""
    bmin = np.minimum(c0.min(axis=1), c1.min(axis=1))
    bmax = np.maximum(c0.max(axis=1), c1.max(axis=1))
    return bool(np.all(np.any((bmin > hi) | (bmax < lo), axis=1)))


@dataclass(frozen=True, eq=False)
class MPMState:
    """Picklable MPM state: particle arrays (world frame, SI) plus the gripper's commanded pose and time."""

    x_m: np.ndarray  # (N, 3) positions
    v_m_s: np.ndarray  # (N, 3) velocities
    C: np.ndarray  # (N, 3, 3) APIC/MLS affine velocity matrix (1/s)
    F: np.ndarray  # (N, 3, 3) elastic deformation gradient
    plastic: np.ndarray  # (N,) accumulated plastic (Hencky) strain
    gripper_position_m: np.ndarray  # (3,)
    gripper_quat_wxyz: np.ndarray  # (4,)
    gripper_width_m: float
    time_s: float = 0.0


def _omega(q0: np.ndarray, q1: np.ndarray, dt: float) -> np.ndarray:
    """Angular velocity (world, rad/s) taking orientation q0 to q1 in dt."""
    qr = geo.quat_multiply(q1, geo.quat_conjugate(q0))
    if qr[0] < 0:
        qr = -qr
    s = np.linalg.norm(qr[1:])
    if s < 1e-12:
        return np.zeros(3)
    return 2 * math.atan2(s, qr[0]) * qr[1:] / s / dt


def _frame(b0: list[Box], b1: list[Box], q0, q1, dt: float) -> ToolFrame:
    w = _omega(np.asarray(q0, float), np.asarray(q1, float), dt)
    return ToolFrame(
        center_m=np.array([b.center_m for b in b0]),
        R_world_box=np.array([b.R_world_box for b in b0]),
        half_extents_m=np.array([b.half_extents_m for b in b0]),
        vel_m_s=np.array([(e.center_m - b.center_m) / dt for b, e in zip(b0, b1)]),
        omega_rad_s=np.tile(w, (len(b0), 1)),
        friction=np.array([b.friction for b in b0], float),
        inner_face=np.array([b.inner_face for b in b0], np.int32),
    )


class MPMSimulator:
    """Explicit MLS-MPM for the scene's ``solver="mpm"`` deformables, behind the Simulator protocol."""

    def __init__(self, scene: SceneSpec, config: MPMConfig = MPMConfig()):
        self.scene = scene
        self.config = config
        self.problem: Problem = build_problem(scene, config)
        # Each rigid object's colliders, for contact reporting.
        self._colliders: dict[str, list[Box]] = {}
        for b in self.problem.static_boxes:
            if b.owner:
                self._colliders.setdefault(b.owner, []).append(b)
        self.tool = scene.gripper.tool
        self._renderer: Any = None  # a SceneRenderer, made at the first screenshot
        self._renderer_size: tuple[int, int] | None = None
        self.last_profile: RolloutProfile | None = None  # the last rollout's
        self.device = "cpu"
        if config.backend == "warp":
            from simpact.sim.mpm import warp_solver  # imports Warp (or raises the install hint)

            self.device = warp_solver.resolve_device(config.device)
        self.name = f"mpm-{config.backend}-{self.device}"

    # --- protocol ---------------------------------------------------------------------------------------
    def initial_state(self) -> MPMState:
        n = len(self.problem.mass_kg)
        g = self.scene.gripper
        return MPMState(
            x_m=self.problem.x0_m.copy(),
            v_m_s=np.zeros((n, 3)),
            C=np.zeros((n, 3, 3)),
            F=np.tile(np.eye(3), (n, 1, 1)),
            plastic=np.zeros(n),
            gripper_position_m=g.start.p,
            gripper_quat_wxyz=g.start.q,
            gripper_width_m=g.start_width_m,
        )

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def make_backend(self, state: MPMState, corners_m: np.ndarray):
        grid = make_grid(self.problem, state.x_m, corners_m, self.config)
        if self.config.backend == "warp":
            from simpact.sim.mpm.warp_solver import WarpMPM

            be: Any = WarpMPM(
                self.problem, grid, self.device, self.config.max_speed_m_s, self.config.layout, self.config.warm_eigen
            )
        else:
            be = NumpyMPM(self.problem, grid)
            be.max_speed = self.config.max_speed_m_s
        be.set_state(state.x_m, state.v_m_s, state.C, state.F, state.plastic)
        return be

    def segment_sim_durations(self, traj: GripperTrajectory, waypoints: Sequence[Waypoint]) -> list[float]:
        """Simulated seconds per waypoint segment (shorter than commanded under quasi-static time scaling)."""
        cfg = self.config
        out = []
        for i, w in enumerate(waypoints):
            if cfg.time_scaling == "real_time":
                out.append(w.duration_s)
                continue
            path = float(np.linalg.norm(traj.positions[i + 1] - traj.positions[i]))
            dwidth = abs(traj.widths[i + 1] - traj.widths[i])
            ang = geo.quat_angle(traj.quats[i], traj.quats[i + 1]) * 0.05  # 5 cm lever arm
            s = max(cfg.min_segment_s, max(path, dwidth, ang) / cfg.quasi_static_speed_m_s)
            out.append(min(w.duration_s, s))
        return out

    def rollout(
        self, state: MPMState, waypoints: Sequence[Waypoint], record: RecordOptions = RecordOptions()
    ) -> Rollout:
        t_wall = time.perf_counter()
        cfg, prob = self.config, self.problem
        prof = RolloutProfile()
        self.last_profile = prof
        wps = tuple(waypoints)
        start = Pose(position=tuple(state.gripper_position_m), quat_wxyz=tuple(state.gripper_quat_wxyz))
        traj = GripperTrajectory(start, state.gripper_width_m, wps)
        durations = self.segment_sim_durations(traj, wps)
        dt = prob.dt_s
        cache: dict[float, tuple] = {}

        def boxes_at(t_cmd: float):
            hit = cache.get(t_cmd)
            if hit is None:
                p, q, w = traj.sample(t_cmd)
                bs = tool_boxes(prob, p, q, w, self.tool, cfg.include_palm)
                hit = (bs, np.stack([_corners(b) for b in bs]), p, q, w)
                if len(cache) > 4:
                    cache.clear()
                cache[t_cmd] = hit
            return hit

        tic = time.perf_counter()
        samples = [boxes_at(t)[1] for t in np.linspace(0.0, traj.duration_s, 20 * max(len(wps), 1) + 1)]
        corners = np.concatenate([c.reshape(-1, 3) for c in samples])
        try:
            be = self.make_backend(state, corners)
        except Exception as exc:  # a solver that cannot be built is an error, not a divergence
            raise SimulationError(f"could not build the MPM solver ({cfg.backend}, {self.device}): {exc}") from exc
        prof.add("setup", tic)
        reach = SLEEP_REACH_CELLS * prob.dx_m  # no collider farther than this from every particle acts on one

        initial = self._snapshot(
            -1,
            state.time_s,
            state.x_m,
            state.gripper_position_m,
            state.gripper_quat_wxyz,
            state.gripper_width_m,
            record,
            prof,
        )
        snaps: list[Snapshot] = []
        traj_rows: list[np.ndarray] = []
        touched: dict[str, bool] = {f"{a}|{b}": False for a, b in record.contact_pairs}
        last_good = state
        failure = None
        sim_time = 0.0
        t_cmd0 = 0.0
        frame_i = 0
        x_now = state.x_m
        lo, hi = x_now.min(axis=0) - reach, x_now.max(axis=0) + reach
        speed = math.inf  # the last simulated frame's largest particle speed; unknown before the first
        for i, (wp_i, s_i) in enumerate(zip(wps, durations)):
            n_sub = max(1, int(math.ceil(s_i / dt)))
            if n_sub > 5_000_000:
                failure = f"waypoint {i} needs {n_sub} substeps at dt={dt:.2e} s; the time step is too small"
                break
            settle = cfg.settle_s if i == len(wps) - 1 else 0.0
            n_settle = int(math.ceil(settle / dt))
            done = 0
            while done < n_sub + n_settle and failure is None:
                nk = min(cfg.substeps_per_frame, (n_sub - done) if done < n_sub else (n_sub + n_settle - done))
                if done < n_sub:
                    ta = t_cmd0 + wp_i.duration_s * done / n_sub
                    tb = t_cmd0 + wp_i.duration_s * (done + nk) / n_sub
                else:
                    ta = tb = t_cmd0 + wp_i.duration_s
                tic = time.perf_counter()
                b0, c0, _, q0, _ = boxes_at(ta)
                b1, c1, _, q1, _ = boxes_at(tb)
                asleep = cfg.sleep_speed_m_s is not None and speed < cfg.sleep_speed_m_s and _all_apart(c0, c1, lo, hi)
                prof.add("tool", tic)
                done += nk
                sim_time += nk * dt
                frame_i += 1
                if asleep:
                    # At rest and out of every moving collider's reach: nothing acts on the material but gravity,
                    # which the table and its own stiffness already balance (docs/mpm.md, "Sleeping").
                    prof.asleep_substeps += nk
                    continue
                tic = time.perf_counter()
                be.run(nk, dt, _frame(b0, b1, q0, q1, nk * dt))
                bad = be.bad_count()
                speed = be.max_speed_since()
                prof.add("solver", tic)
                prof.substeps += nk
                if bad:
                    failure = (
                        f"MPM diverged during waypoint {i} at t={sim_time:.3f} s simulated: {bad} particle "
                        f"updates were NaN/Inf or faster than {cfg.max_speed_m_s} m/s (dt={dt:.2e} s, "
                        f"CFL dt={prob.dt_cfl_s:.2e} s)"
                    )
                    break
                tic = time.perf_counter()
                x_now = be.positions()
                lo, hi = x_now.min(axis=0) - reach, x_now.max(axis=0) + reach
                if record.trajectory and frame_i % record.trajectory_every == 0:
                    traj_rows.append(x_now.ravel())
                prof.add("readback", tic)
                if touched and frame_i % CONTACT_EVERY_FRAMES == 0 and not all(touched.values()):
                    tic = time.perf_counter()
                    self._note_contacts(x_now, b1, touched)
                    prof.add("contacts", tic)
            if failure is not None:
                break
            t_cmd0 += wp_i.duration_s
            tic = time.perf_counter()
            st = be.get_state()
            prof.add("readback", tic)
            if not np.all(np.isfinite(st["x"])):
                failure = f"MPM produced non-finite positions during waypoint {i}"
                break
            p, q, w = traj.sample(t_cmd0)
            last_good = MPMState(
                x_m=st["x"],
                v_m_s=st["v"],
                C=st["C"],
                F=st["F"],
                plastic=st["plastic"],
                gripper_position_m=p,
                gripper_quat_wxyz=q,
                gripper_width_m=float(w),
                time_s=state.time_s + t_cmd0,
            )
            snaps.append(self._snapshot(i, last_good.time_s, st["x"], p, q, w, record, prof))
        return Rollout(
            ok=failure is None,
            waypoints=wps,
            snapshots=tuple(snaps),
            initial=initial,
            failure=failure,
            final_state=last_good,
            trajectory=np.array(traj_rows) if traj_rows else None,
            sim_time_s=sim_time,
            wall_time_s=time.perf_counter() - t_wall,
            solver=self.name,
            contacts=touched,
        )

    def _note_contacts(self, x: np.ndarray, tool: list[Box], touched: dict[str, bool]) -> None:
        """Mark the pairs in contact now: a deformable touches the gripper, a rigid object (its colliders) or
        the table when one of its particles lies within one particle spacing of it; the gripper touches a rigid
        object when a jaw's corner or centre lies inside one of its colliders. Names: the deformables', the
        objects', "gripper", "table"; "*" matches any."""
        d = self.problem.spacing_m

        def closest(points, boxes) -> float:
            return min(float(gg.box_sdf(points, b)[0].min()) for b in boxes)

        near: dict[str, set[str]] = {}
        for name, (a, b) in zip(self.problem.names, self.problem.ranges):
            P = x[a:b]
            hits = {o for o, boxes in self._colliders.items() if closest(P, boxes) <= d}
            if closest(P, tool) <= d:
                hits.add("gripper")
            if float(P[:, 2].min()) <= d:
                hits.add("table")
            near[name] = hits
        pts = np.concatenate([np.vstack([t.center_m, _corners(t)]) for t in tool])
        near["gripper"] = {o for o, boxes in self._colliders.items() if closest(pts, boxes) <= 0.0}
        for key in touched:
            left, right = key.split("|")
            if touched[key]:
                continue
            if left == "*" or right == "*":
                other = right if left == "*" else left
                touched[key] = bool(near.get(other)) or any(other in v for v in near.values())
            else:
                touched[key] = right in near.get(left, set()) or left in near.get(right, set())

    # --- snapshots and screenshots ----------------------------------------------------------------------
    def _snapshot(
        self, index: int, t: float, x: np.ndarray, p, q, w, record: RecordOptions, prof: RolloutProfile | None = None
    ) -> Snapshot:
        tic = time.perf_counter()
        objs: dict[str, ObjectSnapshot] = {}
        for o in self.scene.objects:
            objs[o.name] = ObjectSnapshot(kind="rigid", position_m=o.pose.p, quat_wxyz=o.pose.q)
        for name, (a, b) in zip(self.problem.names, self.problem.ranges):
            objs[name] = deformable_snapshot(x[a:b], self.config.keypoint_voxel_m)
        tac = time.perf_counter()
        shot = self._screenshot(x, p, q, w, record) if record.screenshots else None
        if prof is not None:
            prof.seconds["keypoints"] += tac - tic
            prof.add("screenshots", tac)
        return Snapshot(
            waypoint_index=index,
            time_s=float(t),
            gripper_position_m=np.asarray(p, float),
            gripper_quat_wxyz=np.asarray(q, float),
            gripper_width_m=float(w),
            objects=objs,
            screenshot=shot,
        )

    def _screenshot(self, x: np.ndarray, p, q, w, record: RecordOptions) -> np.ndarray | None:
        try:
            from simpact.sim.mujoco.render import SceneRenderer
        except ImportError:  # the renderer is not part of this build; snapshots carry no image
            return None
        if self._renderer is None or self._renderer_size != (record.width, record.height):
            self.close()
            self._renderer = SceneRenderer(self.scene, width=record.width, height=record.height)
            self._renderer_size = (record.width, record.height)
        rng = np.random.default_rng(0)
        parts, radii = {}, {}
        for name, (a, b) in zip(self.problem.names, self.problem.ranges):
            P = x[a:b]
            k = self.config.screenshot_max_particles
            if len(P) > k:
                P = P[np.sort(rng.choice(len(P), k, replace=False))]
            parts[name] = P
            radii[name] = 0.5 * self.problem.spacing_m * 1.2
        poses = {o.name: (o.pose.p, o.pose.q) for o in self.scene.objects}
        return self._renderer.render(
            np.asarray(p),
            np.asarray(q),
            float(w),
            camera=record.camera,
            object_poses=poses,
            particles=parts,
            particle_radius_m=radii,
        )


def _corners(b: Box) -> np.ndarray:
    s = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float)
    return b.center_m + (s * b.half_extents_m) @ b.R_world_box.T


def with_particles(state: MPMState, x_m: np.ndarray) -> MPMState:
    """A copy of ``state`` with new positions and the material at rest (v = 0, C = 0, F = I)."""
    n = len(x_m)
    return replace(
        state,
        x_m=np.asarray(x_m, float),
        v_m_s=np.zeros((n, 3)),
        C=np.zeros((n, 3, 3)),
        F=np.tile(np.eye(3), (n, 1, 1)),
        plastic=np.zeros(n),
    )


__all__ = ["MPMSimulator", "MPMState", "with_particles"]
