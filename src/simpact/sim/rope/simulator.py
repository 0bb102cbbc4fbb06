"""``RopeSimulator``: the planner's projective-dynamics rope behind the ``Simulator`` protocol.

One step (``dt_s``) of implicit Euler solved by projective dynamics (Bouaziz et al. 2014): the inertial
target ``y = x + h v + h^2 g``; ``iterations`` local-global rounds, where the local step projects every
edge onto its rest length and the global step solves the prefactored banded system (see ``model.py``);
then collisions are resolved by projection (jaw boxes and box obstacles along the SDF normal, the table
plane last), and velocities are the position change over the step, damped. Grasped particles are
kinematic: they are eliminated from the global solve (the matrix is refactored only when the pinned set
changes) and follow the TCP with fixed gripper-frame offsets.

Coulomb friction with the table is part of the solve (docs/rope.md, "Friction"): every particle touching the
table carries a friction force, a force in the global step's right-hand side that is updated between global
steps toward sticking (no slide over the step, an Uzawa step of M/h^2) and projected onto its cone
``|f| <= mu f_n``, warm-started from the previous step (it is part of ``RopeState``); static friction holds
particles whose elastic pull stays inside the cone, and sliding ones feel ``mu f_n`` against their motion.
A rigid object resting on the rope (its footprint over particles at table level) presses those particles with
its weight: their normal force grows by it and the object's underside grips them too (the lower of the rope's
and the object's coefficients), so they are pinned where they lie while the pin's exact reaction (the row
residual of the global system) stays inside that larger cone, and slide out when it does not. The object holds
the rope through weight and friction, whatever it is called and whether or not it is ``fixed``. Frames: world,
z up, table top z = 0; quaternions (w, x, y, z).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Annotated, Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from simpact.core import geometry as geo
from simpact.core.scene import SceneSpec
from simpact.core.types import Pose, Waypoint
from simpact.errors import ConfigError
from simpact.sim.gripper_geometry import JAWS, OrientedBox, box_sdf, finger_boxes
from simpact.sim.protocol import ObjectSnapshot, RecordOptions, Rollout, Snapshot, deformable_snapshot
from simpact.sim.rope.model import (
    DENSE_GAIN_MAX_PARTICLES,
    RopeModel,
    SolverCache,
    banded_rows,
    dense_from_bands,
)
from simpact.sim.trajectory import GripperTrajectory

TOUCH_TOL_M = 1e-4  # a particle this close above the table (centre at radius + this) touches it


class RopeConfig(BaseModel):
    """Solver settings for the projective-dynamics rope (SI units)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    dt_s: Annotated[float, Field(gt=0, le=0.05)] = 0.004
    iterations: Annotated[int, Field(ge=1, le=200)] = 8
    stretch_scale: Annotated[float, Field(gt=0)] = 1.0  # multiplies E A / l
    bending_scale: Annotated[float, Field(ge=0)] = 1.0  # multiplies E I / l^3
    damping_per_s: Annotated[float, Field(ge=0)] = 1.0  # velocity decay rate, plus the material's
    gravity_m_s2: tuple[float, float, float] | None = None  # None: the scene's gravity
    grasp_margin_m: Annotated[float, Field(ge=0)] = 0.002  # closing below 2 r + this grasps
    release_margin_m: Annotated[float, Field(ge=0)] = 0.004  # opening beyond 2 r + this releases
    static_obstacles: bool = True  # box-shaped rigid objects push the rope out (they never move)
    press_under_objects: bool = True  # a rigid object resting on rope particles presses them with its weight
    settle_s: Annotated[float, Field(ge=0)] = 0.25  # extra time after the last waypoint, gripper held
    voxel_m: Annotated[float, Field(gt=0)] = 0.02  # keypoint voxel size in snapshots
    max_stretch_ratio: Annotated[float, Field(gt=1)] = 1.5  # divergence: an edge longer than this x rest
    max_speed_m_s: Annotated[float, Field(gt=0)] = 20.0  # divergence: a particle faster than this
    domain_margin_m: Annotated[float, Field(gt=0)] = 2.0  # divergence: farther than this beyond the table
    check_every: Annotated[int, Field(ge=1)] = 5  # divergence check period in steps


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
        h = config.dt_s
        self._ab = self.model.system_bands(h)
        self._solvers = SolverCache(self._ab)
        self._free_solver = self._solvers.get(np.zeros(self.model.n, bool))  # factored once up front
        self._wl = self.model.w_stretch * self.model.rest_len_m
        self._m_h2 = (self.model.mass_kg / h**2)[:, None]
        self._damp = np.exp(-self.model.damping_per_s * h)[:, None]
        self._active_edge = self.model.w_stretch > 0
        self._obstacles = (
            [(i, _box_of(o)) for i, o in enumerate(scene.objects) if o.shape == "box"]
            if config.static_obstacles
            else []
        )
        self._holders = _holders(self.model, scene.objects, self.gravity) if config.press_under_objects else []
        self._holder_bottom = {hd.obstacle: hd.bottom_z_m for hd in self._holders}
        self._threaded_all = np.unique(np.concatenate([hd.threaded_idx for hd in self._holders] or [np.zeros(0, int)]))
        self._loads_cache: tuple[Any, tuple[np.ndarray, np.ndarray, dict[int, np.ndarray]]] | None = None
        # The system matrix, dense, for the pressed particles' reactions (a few rows of Q x).
        self._Q_dense = (
            dense_from_bands(self._ab) if self._holders and self.model.n <= DENSE_GAIN_MAX_PARTICLES else None
        )
        self._mg_n = self.model.mass_kg * max(-float(self.gravity[2]), 0.0)  # (N,) own weight on the table, N
        self._mu = self.model.friction  # (N,) rope-table Coulomb coefficient: the rope material's own
        self._cap_own = self._mu * self._mg_n  # (N,) friction bound of a particle carrying only its own weight
        self._r_touch = self.model.radius_m + TOUCH_TOL_M
        self._step_xy = self._m_h2 * np.array([1.0, 1.0, 0.0])  # (N, 3) the friction update's step, N/m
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
            stuck=self._pressed(self.model.x0_m),
        )

    def _pressed(self, x: np.ndarray) -> np.ndarray:
        """(N,) bool: particles a resting object presses onto the table (they start in static friction)."""
        if not self._holders:
            return np.zeros(self.model.n, bool)
        return self._object_loads(x)[0] > 0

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

        x, v = state.x_m.copy(), state.v_m_s.copy()
        attached, offsets = state.attached.copy(), state.offsets_tcp_m.copy()
        f_tab = state.table_force_n.copy() if state.table_force_n is not None else np.zeros_like(x)
        stuck = state.stuck.copy() if state.stuck is not None else self._pressed(x)
        ct = (f_tab, stuck & ~attached)  # the contact state carried from step to step
        p, q, w = state.gripper_pos_m.copy(), state.gripper_quat_wxyz.copy(), state.gripper_width_m
        t0 = state.time_s
        initial = self._snapshot(-1, t0, x, p, q, w, record)
        snaps: list[Snapshot] = []
        frames: list[np.ndarray] = []
        traj_rows: list[np.ndarray] = []
        touched: dict[str, bool] = {}
        good = (x.copy(), v.copy(), attached.copy(), offsets.copy(), 0, p.copy(), q.copy(), w, ct)
        failure = None
        wp_i = 0
        for k in range(1, total + 1):
            t_rel = k * h
            p_new, q_new, w_new = traj.sample(min(t_rel, traj.duration_s))
            x, v, attached, offsets, ct = self._step(
                x, v, attached, offsets, ct, p_new, q_new, w_new, w, touched, record
            )
            p, q, w = p_new, q_new, w_new
            boundary = wp_i < len(ends) and k == ends[wp_i] + (settle if wp_i == len(ends) - 1 else 0)
            if k % cfg.check_every == 0 or boundary or k == total:
                failure = self._diverged(x, v)
                if failure is not None:
                    failure = f"{failure} at t={t0 + t_rel:.3f} s (waypoint {wp_i})"
                    break
                good = (x.copy(), v.copy(), attached.copy(), offsets.copy(), k, p.copy(), q.copy(), w, ct)
            if record.trajectory and k % record.trajectory_every == 0:
                traj_rows.append(np.concatenate([x.ravel(), v.ravel()]))
            if frame_every and k % frame_every == 0:
                frames.append(self._render(x, p, q, w, record))
            if boundary:
                snaps.append(self._snapshot(wp_i, t0 + t_rel, x, p, q, w, record))
                wp_i += 1
        gx, gv, ga, go, gk, gp, gq, gw, gf = good
        final_state = RopeState(
            x_m=gx, v_m_s=gv, attached=ga, offsets_tcp_m=go, time_s=t0 + gk * h,
            gripper_pos_m=gp, gripper_quat_wxyz=gq, gripper_width_m=float(gw), table_force_n=gf[0], stuck=gf[1],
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
            sim_time_s=gk * h,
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
    def _step(self, x, v, attached, offsets, ct, p, q, w, w_prev, touched, record):
        cfg, h, mdl = self.config, self.config.dt_s, self.model
        r = mdl.radius_m
        R = geo.quat_to_matrix(q)
        f_tab, stuck = ct
        # Grasp: closing through 2 r + margin catches the particles between the jaws; opening releases them.
        release = w > 2 * r + cfg.release_margin_m
        if attached.any() and (release & attached).any():
            attached = attached & ~release
        thr = 2 * r + cfg.grasp_margin_m
        crossing = (w_prev > thr) & (w <= thr)
        if crossing.any():
            inside = crossing & ~attached & grasp_region(x, p, q, w_prev, r, self.tool)
            if inside.any():
                attached = attached | inside
                offsets = offsets.copy()
                offsets[inside] = (x[inside] - p) @ R
        any_held = bool(attached.any())
        any_stuck = bool(stuck.any())
        if any_held and any_stuck:
            stuck = stuck & ~attached
        pins = attached | stuck if any_stuck else attached  # stuck: pressed by an object, in static friction
        pinned = any_held or any_stuck
        solver = self._solvers.get(pins) if pinned else self._free_solver
        x_prev = x
        y = x + h * v + (h * h) * self.gravity
        base = self._m_h2 * y
        free_base = base
        if pinned:
            target = p + offsets @ R.T if not any_stuck else np.where(attached[:, None], p + offsets @ R.T, x_prev)
            base = base + solver.pinned_offset(target)
            xt = target[pins]
            base[pins] = xt

        # Table friction (Coulomb) inside the iteration: lam (N, 3) is the friction force (N, in x and y) on each
        # particle touching the table, updated between global steps toward sticking (no slide over the step) and
        # projected onto its cone |lam| <= mu f_n; warm-started from the last step.
        under = None
        cap = self._cap_own
        if self._holders:
            load, top_cap, under = self._object_loads(x_prev)
            cap = self._mu * (self._mg_n + load) + top_cap
        touch = x_prev[:, 2] <= self._r_touch
        if pinned:
            touch &= ~pins
        nc = bool(touch.any())
        if nc:
            # Every row carries a force (N, 3), zero in z and wherever the bound is 0 (not touching): no gathers.
            cap2 = np.where(touch, cap, 0.0) ** 2
            lam = f_tab.copy()
            lam[:, 2] = 0.0
            lam *= np.sqrt(np.minimum(1.0, cap2 / (np.einsum("ij,ij->i", lam, lam) + 1e-300)))[:, None]
            step = self._step_xy  # M / h^2 in x and y: below the system's stiffness in every mode, so stable
            step_xprev = step * x_prev
            gc = solver.gain_compliance
            if gc is not None:
                stacked = np.empty((gc.shape[1], 3))  # [w p; f] for one product with [G | Q^-1]

        wl = self._wl
        xb = solver.solve(base)  # the inertial part of every global solve
        xk = y  # warm start: the local step begins from the inertial prediction
        if pinned:
            xk = y.copy()
            xk[pins] = xt
        gain = solver.gain
        pe = None
        n1 = mdl.n - 1
        for it in range(cfg.iterations):
            if nc and it % 2:  # every other round: the force converges across steps (warm start), at half the cost
                lam += step_xprev - step * xk  # toward no slide over the step, then back onto the cone
                lam *= np.sqrt(np.minimum(1.0, cap2 / (np.einsum("ij,ij->i", lam, lam) + 1e-300)))[:, None]
            d = xk[1:] - xk[:-1]
            pe = d * (wl / np.sqrt(np.einsum("ij,ij->i", d, d)))[:, None]  # w_e * projected edge
            if gain is not None:
                if nc:
                    stacked[:n1] = pe
                    stacked[n1:] = lam
                    xk = xb + gc @ stacked
                else:
                    xk = xb + gain @ pe
            else:
                b = base.copy()
                b[1:] += pe
                b[:-1] -= pe
                if nc:
                    b += lam
                if pinned:
                    b[pins] = xt
                xk = solver.solve(b)
        stuck_next = np.zeros_like(attached)
        if nc:
            f_new = lam
            f_new[:, 2] = np.sqrt(cap2)  # the friction bound used (N)
        else:
            f_new = np.zeros_like(x)
        if any_stuck:
            # A pressed particle's pin reaction Q x - b (its row residual in the global system) against its cone:
            # outside it (or pulling off the table against the object's weight), the particle slides from now on.
            si = np.flatnonzero(stuck)
            rhs = free_base[si]
            if pe is not None:  # + (A^T w p) on these rows: w p of the edge into the particle minus the one out
                pe_pad = np.zeros((mdl.n + 1, 3))
                pe_pad[1:-1] = pe
                rhs = rhs + pe_pad[si] - pe_pad[si + 1]
            Qx = self._Q_dense[si] @ xk if self._Q_dense is not None else banded_rows(self._ab, xk, si)
            f = Qx - rhs  # (S, 3) the table's and the object's force
            ft2, cs = np.einsum("ij,ij->i", f[:, :2], f[:, :2]), cap[si]
            stuck_next[si] = (f[:, 2] + load[si] > 0.0) & (ft2 <= cs * cs)
            f[:, :2] *= np.sqrt(np.minimum(1.0, cs * cs / (ft2 + 1e-300)))[:, None]
            f[:, 2] = cs
            f_new[si] = f

        # Collisions: jaws and obstacles push out along the SDF normal; the table last.
        free = ~attached
        pushed = np.zeros_like(attached)
        jaw_hit = self._jaw_candidates(xk, p, R, w, free)
        if jaw_hit is not None:
            idx = np.flatnonzero(jaw_hit)
            sub = xk[idx]
            on_tab = sub[:, 2] <= r[idx] + 1e-3
            for box in finger_boxes(p, q, w, self.tool):
                sub, _ = _push_out(sub, r[idx], box, np.ones(len(idx), bool), on_tab)
            jaw_hit[idx] = np.any(sub != xk[idx], axis=1)
            xk[idx] = sub
            pushed |= jaw_hit
        for k, box in self._obstacles:
            bottom = self._holder_bottom.get(k)
            # An object the rope runs under rests on it: at table level the rope passes beneath it, not into it.
            mask = free if bottom is None else free & (xk[:, 2] > bottom + 2 * r)
            xk, hit = _push_out(xk, r, box, mask)
            pushed |= hit
        contact = xk[:, 2] < r
        xk[contact, 2] = r[contact]
        if under is not None:
            pressed = load > 0  # a resting object keeps the particles it rests on down on the table
            xk[pressed, 2] = r[pressed]
            if nc:  # a pressed particle that friction brought to rest within its cone sticks again
                inner = touch & (np.einsum("ij,ij->i", f_new[:, :2], f_new[:, :2]) < 0.98 * cap2)
                stuck_next |= pressed & inner
            stuck_next &= pressed & ~pushed
        if any_held:
            xk[attached] = p + offsets[attached] @ R.T
        v = (xk - x_prev) * (self._damp / h)
        if record.contact_pairs:
            self._note_contacts(touched, record, contact | touch, jaw_hit, attached)
        return xk, v, attached, offsets, (f_new, stuck_next)

    def _object_loads(self, x: np.ndarray):
        """Per particle (N,): the downward force (N) of rigid objects resting on it, the friction bound (N) their
        undersides add, and per holder the particles it rests on (or None without holders)."""
        n = self.model.n
        if not self._holders:
            return np.zeros(n), np.zeros(n), None
        key = x[self._threaded_all].tobytes()  # pressed particles at rest: the same answer as last step
        if self._loads_cache is not None and self._loads_cache[0] == key:
            return self._loads_cache[1]
        load, top = np.zeros(n), np.zeros(n)
        under = {}
        for hd in self._holders:
            idx = hd.threaded_idx
            xi = x[idx]
            local = (xi - hd.center_m) @ hd.R_world_obj
            ok = (
                (np.abs(local[:, 0]) <= hd.half_m[0])
                & (np.abs(local[:, 1]) <= hd.half_m[1])
                & (xi[:, 2] <= hd.bottom_z_m + 2 * self.model.radius_m[idx])
            )
            inside = np.zeros(n, bool)
            inside[idx[ok]] = True
            under[hd.obstacle] = inside
            c = int(ok.sum())
            if c:
                share = hd.weight_n / c
                load[inside] += share
                top[inside] += hd.mu_top[inside] * share
        self._loads_cache = (key, (load, top, under))
        return load, top, under

    def _jaw_candidates(self, x, p, R, w, free) -> np.ndarray | None:
        """(N,) mask of free particles inside the jaws' bounding region (TCP frame), or None if there are none."""
        jaw = JAWS[self.tool]
        hx, hy, hz = jaw.half_extents_m
        local = (x - p) @ R
        r = self.model.radius_m
        near = (
            free
            & (np.abs(local[:, 0]) < hx + r)
            & (np.abs(local[:, 1]) < w / 2 + 2 * hy + r)
            & (np.abs(local[:, 2] - jaw.z_center_m) < hz + r)
        )
        return near if near.any() else None

    def _note_contacts(self, touched, record, table_contact, jaw_hit, attached) -> None:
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
                    hit |= bool(table_contact[sl].any())
                if other in ("gripper", "*"):
                    hit |= bool(attached[sl].any()) or (jaw_hit is not None and bool(jaw_hit[sl].any()))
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
    def _snapshot(self, i, t, x, p, q, w, record) -> Snapshot:
        objects: dict[str, ObjectSnapshot] = {}
        for name, sl in zip(self.model.names, self.model.slices, strict=True):
            objects[name] = deformable_snapshot(x[sl], voxel_m=self.config.voxel_m, ordered=True)
        for o in self.scene.objects:  # the rope solver treats rigid objects as static
            objects[o.name] = ObjectSnapshot(kind="rigid", position_m=o.pose.p, quat_wxyz=o.pose.q)
        shot = self._render(x, p, q, w, record) if record.screenshots else None
        return Snapshot(
            waypoint_index=i,
            time_s=float(t),
            gripper_position_m=np.array(p, float),
            gripper_quat_wxyz=np.array(q, float),
            gripper_width_m=float(w),
            objects=objects,
            screenshot=shot,
        )

    def _render(self, x, p, q, w, record) -> np.ndarray:
        from simpact.sim.mujoco.render import SceneRenderer  # lazy: pulls in MuJoCo's GL context

        size = (record.width, record.height)
        if self._renderer is None or self._renderer_size != size:
            self.close()
            self._renderer = SceneRenderer(self.scene, width=record.width, height=record.height)
            self._renderer_size = size
        parts = {n: x[sl] for n, sl in zip(self.model.names, self.model.slices, strict=True)}
        radii = {
            n: float(self.model.radius_m[sl][0]) for n, sl in zip(self.model.names, self.model.slices, strict=True)
        }
        poses = {o.name: (o.pose.p, o.pose.q) for o in self.scene.objects}
        return self._renderer.render(
            p, q, w, camera=record.camera, object_poses=poses, particles=parts, particle_radius_m=radii
        )

    def __getstate__(self):
        d = self.__dict__.copy()
        d["_renderer"], d["_renderer_size"] = None, None
        return d


def grasp_region(points_m, tcp_pos_m, tcp_quat_wxyz, width_m: float, radius_m, tool: str = "fingers") -> np.ndarray:
    """(N,) bool: points (N, 3) whose sphere lies between the jaws of an opening ``width_m``.

    Between means: within the inner gap along the gripper's y axis, within the jaw's x extent and along
    the jaw's z extent (each widened by the radius). Both the rope solver and the MuJoCo benchmark grasp
    the particles this selects when the jaws close.
    """
    jaw = JAWS[tool]
    R = geo.quat_to_matrix(np.asarray(tcp_quat_wxyz, float))
    local = (np.asarray(points_m, float) - np.asarray(tcp_pos_m, float)) @ R  # (N, 3) in the TCP frame
    r = np.broadcast_to(np.asarray(radius_m, float), (len(local),))
    hx, _, hz = jaw.half_extents_m
    return (
        (np.abs(local[:, 0]) <= hx + r)
        & (np.abs(local[:, 1]) <= width_m / 2 + r)
        & (local[:, 2] >= jaw.z_center_m - hz - r)
        & (local[:, 2] <= jaw.z_center_m + hz + r)
    )


def clamped_particles(x_m: np.ndarray, radius_m: np.ndarray, objects) -> np.ndarray:
    """(N,) bool: rope particles that some rigid object in ``objects`` rests on (see ``particles_under``)."""
    out = np.zeros(len(x_m), bool)
    for o in objects:
        out |= particles_under(x_m, radius_m, o)
    return out


def particles_under(x_m: np.ndarray, radius_m: np.ndarray, obj) -> np.ndarray:
    """(N,) bool: rope particles (N, 3) that the rigid object ``obj`` rests on.

    A particle is under the object when its centre lies inside the object's footprint (its upright bounding box in
    the object frame, xy) and less than its diameter above the object's bottom (a perceived rope floats a little
    above its radius): the rope runs under the object, which rests on it (the rope solver keeps rigid objects
    static). Such an object does not push rope
    particles at table level out of its box (the rope passes beneath it), only higher ones.
    """
    R = geo.quat_to_matrix(obj.pose.q)
    local = (x_m - obj.pose.p) @ R  # object frame
    half = np.array(obj.size_m) / 2
    bottom = float(obj.pose.p[2] - np.abs(R[2]) @ half)  # lowest point of the bounding box, world z
    return (np.abs(local[:, 0]) <= half[0]) & (np.abs(local[:, 1]) <= half[1]) & (x_m[:, 2] <= bottom + 2 * radius_m)


@dataclass(frozen=True, eq=False)
class _Holder:
    """A rigid object resting on rope particles: it presses them with its weight and grips them with its underside."""

    obstacle: int  # the object's index in the scene
    center_m: np.ndarray  # (3,)
    R_world_obj: np.ndarray  # (3, 3)
    half_m: np.ndarray  # (3,) half extents of its bounding box
    bottom_z_m: float
    weight_n: float  # its weight along the table normal, N
    threaded_idx: np.ndarray  # (T,) the particles the rope runs under it with, at the start
    mu_top: np.ndarray  # (N,) rope-object friction: the lower of the two coefficients (docs/contacts.md)


def _holders(model: RopeModel, objects, gravity: np.ndarray) -> list[_Holder]:
    out = []
    for i, o in enumerate(objects):
        threaded = particles_under(model.x0_m, model.radius_m, o)
        if not threaded.any():
            continue
        R = geo.quat_to_matrix(o.pose.q)
        half = np.array(o.size_m) / 2
        out.append(
            _Holder(
                obstacle=i,
                center_m=np.array(o.pose.p, float),
                R_world_obj=R,
                half_m=half,
                bottom_z_m=float(o.pose.p[2] - np.abs(R[2]) @ half),
                weight_n=o.mass_kg * max(-float(gravity[2]), 0.0),
                threaded_idx=np.flatnonzero(threaded),
                mu_top=np.minimum(model.friction, o.friction),
            )
        )
    return out


def _box_of(obj) -> OrientedBox:
    return OrientedBox(
        center_m=obj.pose.p,
        R_world_box=geo.quat_to_matrix(obj.pose.q),
        half_extents_m=np.array(obj.size_m) / 2,
    )


def _push_out(
    x: np.ndarray, r: np.ndarray, box: OrientedBox, free: np.ndarray, on_table: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Move free particles whose sphere (radius ``r``) overlaps ``box`` out along the SDF normal.

    Particles resting on the table (``on_table``) are never pushed down into it: a fingertip pressing a
    rope against the table would stop on the table, so only the horizontal part of the push is kept.
    """
    d, n = box_sdf(x, box)
    hit = (d < r) & free
    if hit.any():
        x = x.copy()
        if on_table is not None:
            n = n.copy()
            n[:, 2] = np.where(on_table, np.maximum(n[:, 2], 0.0), n[:, 2])
        x[hit] += n[hit] * (r[hit] - d[hit])[:, None]
    return x, hit
