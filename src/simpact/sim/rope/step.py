"""One step (``dt_s``) of the projective-dynamics rope over a frozen ``StepState`` (docs/rope.md).

The step is implicit Euler solved by projective dynamics (Bouaziz et al. 2014) in four parts: the grasp (jaws
closing through a particle's diameter catch it, opening releases it; held particles are kinematic, at fixed
TCP-frame offsets), the friction solve (``iterations`` local-global rounds from the inertial target
``y = x + h v + h^2 g``, every edge projected onto its rest length and the prefactored banded system solved,
with the table's Coulomb friction as a right-hand-side force updated toward sticking and projected onto its
cone ``|f| <= mu f_n``), the stick or slip of particles pressed under a resting object (pinned while their pin
reaction stays inside their larger cone), and collisions (jaws and box obstacles push out along the SDF
normal, the table last). Velocities are the position change over the step, damped. Frames: world, z up,
table top z = 0; quaternions (w, x, y, z).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from simpact.core import geometry as geo
from simpact.core.scene import SceneSpec
from simpact.sim.gripper_geometry import finger_boxes
from simpact.sim.rope.config import RopeConfig
from simpact.sim.rope.contact import (
    TOUCH_TOL_M,
    ObjectLoads,
    box_of,
    grasp_region,
    holders,
    jaw_candidates,
    push_out,
)
from simpact.sim.rope.model import (
    DENSE_GAIN_MAX_PARTICLES,
    BandedSolver,
    RopeModel,
    SolverCache,
    banded_rows,
    dense_from_bands,
)


class GripperPose(NamedTuple):
    """The TCP's pose and the jaws' opening at one instant (world frame)."""

    pos_m: np.ndarray  # (3,)
    quat_wxyz: np.ndarray  # (4,)
    width_m: float


@dataclass(frozen=True, eq=False)
class StepState:
    """The rope and the gripper at one instant of a rollout: what a step maps to the next (world frame, SI units).

    A step builds new arrays and never writes into a state's."""

    x_m: np.ndarray  # (N, 3) particle positions
    v_m_s: np.ndarray  # (N, 3) particle velocities
    attached: np.ndarray  # (N,) bool: held by the gripper
    offsets_tcp_m: np.ndarray  # (N, 3) held particles' positions in the TCP frame
    table_force_n: np.ndarray  # (N, 3) per particle on the table: the friction force (x, y) and its bound (z), N
    stuck: np.ndarray  # (N,) bool: pressed under a resting object and in static friction, not held
    gripper: GripperPose


class Touches(NamedTuple):
    """Which particles touched what during one step (the rollout's contact report)."""

    table: np.ndarray  # (N,) bool: on the table or carrying its friction
    jaws: np.ndarray | None  # (N,) bool: pushed by a jaw; None when no particle came near the jaws
    held: np.ndarray  # (N,) bool: held by the gripper


# A step's intermediate values are named tuples: a frozen dataclass costs three times as much to build, per step.
class _Grasp(NamedTuple):
    """Which particles the gripper holds over one step, and where in its frame."""

    attached: np.ndarray  # (N,) bool
    offsets_tcp_m: np.ndarray  # (N, 3) held particles' positions in the TCP frame
    any: bool  # whether any particle is held


class _System(NamedTuple):
    """One step's global system: the factored matrix for its pinned set and the right-hand side."""

    solver: BandedSolver
    y_m: np.ndarray  # (N, 3) inertial target x + h v + h^2 g
    base: np.ndarray  # (N, 3) M/h^2 y plus the pinned particles' pull; pinned rows hold their targets
    free_base: np.ndarray  # (N, 3) M/h^2 y alone
    pins: np.ndarray | None  # (N,) bool: held or stuck particles; None when there are none
    pinned_x_m: np.ndarray | None  # (P, 3) where the pinned particles are this step
    stuck: np.ndarray | None  # (N,) bool: pinned by static friction under a resting object; None when none was


class _Table(NamedTuple):
    """One step's contact with the table: who touches it, the friction bounds, what resting objects press."""

    touch: np.ndarray  # (N,) bool: free particles on the table at the step's start
    any: bool  # whether any particle touches it
    cap_n: np.ndarray  # (N,) friction bound mu f_n (own weight plus resting objects'), N
    cap2: np.ndarray  # (N,) cap_n^2 where touching, else 0 (all 0, unused, when nothing touches)
    load_n: np.ndarray  # (N,) downward force of resting objects, N


def _onto_cone(lam: np.ndarray, cap2: np.ndarray) -> None:
    """Scale each force row (N, 3) of ``lam`` in place back inside its cone ``|f|^2 <= cap2``."""
    lam *= np.sqrt(np.minimum(1.0, cap2 / (np.einsum("ij,ij->i", lam, lam) + 1e-300)))[:, None]


class RopeStepper:
    """The step's fixed data (material weights, contacts, factored systems) and the step itself."""

    def __init__(self, model: RopeModel, scene: SceneSpec, config: RopeConfig, gravity_m_s2: np.ndarray):
        h = config.dt_s
        self.model, self.config, self.tool, self.gravity_m_s2 = model, config, scene.gripper.tool, gravity_m_s2
        self.ab = model.system_bands(h)  # (3, N) lower band storage of the system matrix
        self.solvers = SolverCache(self.ab)
        self.free_solver = self.solvers.get(np.zeros(model.n, bool))  # factored once up front
        self._w_rest_n = model.w_stretch * model.rest_len_m  # (N-1,) w_e l_e: the projected edge's scale
        self._m_h2 = (model.mass_kg / h**2)[:, None]  # (N, 1) M / h^2, N/m
        self._damp = np.exp(-model.damping_per_s * h)[:, None]  # (N, 1) velocity decay over a step
        self._obstacles = (
            [(i, box_of(o)) for i, o in enumerate(scene.objects) if o.shape == "box"] if config.static_obstacles else []
        )
        self.loads = ObjectLoads(
            holders(model, scene.objects, gravity_m_s2) if config.press_under_objects else [], model.radius_m
        )
        # The system matrix, dense, for the pressed particles' reactions (a few rows of Q x).
        self._Q_dense = (
            dense_from_bands(self.ab) if self.loads.holders and model.n <= DENSE_GAIN_MAX_PARTICLES else None
        )
        self._no_load = np.zeros(model.n)
        self._mg_n = model.mass_kg * max(-float(gravity_m_s2[2]), 0.0)  # (N,) own weight on the table, N
        self._mu = model.friction  # (N,) rope-table Coulomb coefficient: the rope material's own
        self._cap_own = self._mu * self._mg_n  # (N,) friction bound of a particle carrying only its own weight
        self._touch_z_m = model.radius_m + TOUCH_TOL_M  # (N,)
        self._friction_step = self._m_h2 * np.array([1.0, 1.0, 0.0])  # (N, 3) the friction update's step, N/m
        self._R_cache: tuple[bytes, np.ndarray] = (b"", np.eye(3))  # orientation bytes, R_world_tcp

    def pressed(self, x_m: np.ndarray) -> np.ndarray:
        """(N,) bool: particles a resting object presses onto the table (they start in static friction)."""
        if not self.loads.holders:
            return np.zeros(self.model.n, bool)
        return self.loads(x_m)[0] > 0

    def step(self, s: StepState, gripper: GripperPose) -> tuple[StepState, Touches]:
        """The state one step after ``s``, the gripper moving to ``gripper``, and what the rope touched."""
        R = self._rotation(gripper.quat_wxyz)
        grasp = self._grasp(s, gripper, R)
        system = self._system(s, gripper, R, grasp)
        table = self._table(s.x_m, system.pins)
        xk, pe, f_new = self._friction_solve(system, table, s.x_m, s.table_force_n)
        stuck_next = self._stick_or_slip(system, table, xk, pe, f_new)
        xk, stuck_next, touches = self._collide(xk, gripper, R, grasp, table, f_new, stuck_next)
        v = (xk - s.x_m) * (self._damp / self.config.dt_s)
        return StepState(xk, v, grasp.attached, grasp.offsets_tcp_m, f_new, stuck_next, gripper), touches

    def _rotation(self, quat_wxyz: np.ndarray) -> np.ndarray:
        """``R_world_tcp`` (3, 3), kept while the orientation stays the same bits (most steps of most plans)."""
        key = quat_wxyz.tobytes()
        if key != self._R_cache[0]:
            self._R_cache = (key, geo.quat_to_matrix(quat_wxyz))  # one tuple: a reader never sees a half update
        return self._R_cache[1]

    def _grasp(self, s: StepState, g: GripperPose, R: np.ndarray) -> _Grasp:
        """Jaws closing through ``2 r + grasp margin`` catch the particles between them; opening releases them."""
        cfg, r = self.config, self.model.radius_m
        attached, offsets = s.attached, s.offsets_tcp_m
        release = g.width_m > 2 * r + cfg.release_margin_m
        if attached.any() and (release & attached).any():
            attached = attached & ~release
        thr = 2 * r + cfg.grasp_margin_m
        crossing = (s.gripper.width_m > thr) & (g.width_m <= thr)
        if crossing.any():
            inside = crossing & ~attached & grasp_region(s.x_m, g.pos_m, g.quat_wxyz, s.gripper.width_m, r, self.tool)
            if inside.any():
                attached = attached | inside
                offsets = offsets.copy()
                offsets[inside] = (s.x_m[inside] - g.pos_m) @ R
        return _Grasp(attached, offsets, bool(attached.any()))

    def _system(self, s: StepState, g: GripperPose, R: np.ndarray, grasp: _Grasp) -> _System:
        """The inertial target and the global system with held particles at the TCP and stuck ones where they lie."""
        h, (attached, offsets, any_held) = self.config.dt_s, grasp
        y = s.x_m + h * s.v_m_s + (h * h) * self.gravity_m_s2
        base = self._m_h2 * y
        any_stuck = bool(s.stuck.any())
        if not (any_held or any_stuck):
            return _System(self.free_solver, y, base, base, None, None, None)
        stuck = s.stuck & ~attached if any_held and any_stuck else s.stuck  # a particle caught by the jaws is held
        pins = attached | stuck if any_stuck else attached
        solver = self.solvers.get(pins)
        target = (
            g.pos_m + offsets @ R.T if not any_stuck else np.where(attached[:, None], g.pos_m + offsets @ R.T, s.x_m)
        )
        pinned_base = base + solver.pinned_offset(target)
        xt = target[pins]
        pinned_base[pins] = xt
        return _System(solver, y, pinned_base, base, pins, xt, stuck if any_stuck else None)

    def _table(self, x_m: np.ndarray, pins: np.ndarray | None) -> _Table:
        """Free particles on the table at the step's start, and their friction bounds under any resting object."""
        cap, load = self._cap_own, self._no_load
        if self.loads.holders:
            load, top_cap = self.loads(x_m)
            cap = self._mu * (self._mg_n + load) + top_cap
        touch = x_m[:, 2] <= self._touch_z_m
        if pins is not None:
            touch &= ~pins
        nc = bool(touch.any())
        cap2 = np.where(touch, cap, 0.0) ** 2 if nc else self._no_load
        return _Table(touch, nc, cap, cap2, load)

    def _friction_solve(
        self, system: _System, table: _Table, x_m: np.ndarray, f_prev_n: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Local-global rounds with table friction from ``x_m``: positions (N, 3), the last round's projected edges
        ``w_e p_e`` (N-1, 3) and each particle's friction force (x, y) and bound (z) (N, 3), warm-started."""
        nc, cap2, pins, xt, base, solver = (
            table.any,
            table.cap2,
            system.pins,
            system.pinned_x_m,
            system.base,
            system.solver,
        )
        # The dense path's matrix ([G | Q^-1] with friction, G without), or None: a banded solve per round.
        dense = solver.gain_compliance if nc else solver.gain
        if nc:
            # Every row carries a force (N, 3), zero in z and wherever the bound is 0 (not touching): no gathers.
            lam = f_prev_n.copy()
            lam[:, 2] = 0.0
            _onto_cone(lam, cap2)
            step = self._friction_step  # M / h^2 in x and y: below the system's stiffness in every mode, so stable
            step_xprev = step * x_m
            if dense is not None:
                stacked = np.empty((dense.shape[1], 3))  # [w p; f] for one product with [G | Q^-1]
        wl = self._w_rest_n
        xb = solver.solve(base)  # the inertial part of every global solve
        xk = system.y_m  # warm start: the local step begins from the inertial prediction
        if pins is not None:
            xk = system.y_m.copy()
            xk[pins] = xt
        n1 = self.model.n - 1
        for it in range(self.config.iterations):
            if nc and it % 2:  # every other round: the force converges across steps (warm start), at half the cost
                lam += step_xprev - step * xk  # toward no slide over the step, then back onto the cone
                _onto_cone(lam, cap2)
            d = xk[1:] - xk[:-1]
            pe = d * (wl / np.sqrt(np.einsum("ij,ij->i", d, d)))[:, None]  # w_e * projected edge
            if dense is not None:
                if nc:
                    stacked[:n1] = pe
                    stacked[n1:] = lam
                    xk = xb + dense @ stacked
                else:
                    xk = xb + dense @ pe
            else:
                b = base.copy()
                b[1:] += pe
                b[:-1] -= pe
                if nc:
                    b += lam
                if pins is not None:
                    b[pins] = xt
                xk = solver.solve(b)
        if nc:
            f_new = lam
            f_new[:, 2] = np.sqrt(cap2)  # the friction bound used (N)
        else:
            f_new = np.zeros_like(x_m)
        return xk, pe, f_new

    def _stick_or_slip(
        self, system: _System, table: _Table, xk: np.ndarray, pe: np.ndarray, f_new: np.ndarray
    ) -> np.ndarray:
        """(N,) bool: the pressed particles whose pin reaction stays inside their cone (and writes their rows of
        ``f_new``); outside it, or pulled off the table against the object's weight, a particle slides from now on."""
        stuck_next = np.zeros(self.model.n, bool)
        if system.stuck is None:
            return stuck_next
        # The pin reaction is Q x - b, the particle's row residual in the global system.
        si = np.flatnonzero(system.stuck)
        pe_pad = np.zeros((self.model.n + 1, 3))  # + (A^T w p) on these rows: w p of the edge in minus the one out
        pe_pad[1:-1] = pe
        rhs = system.free_base[si] + pe_pad[si] - pe_pad[si + 1]
        Qx = self._Q_dense[si] @ xk if self._Q_dense is not None else banded_rows(self.ab, xk, si)
        f = Qx - rhs  # (S, 3) the table's and the object's force
        ft2, cs = np.einsum("ij,ij->i", f[:, :2], f[:, :2]), table.cap_n[si]
        stuck_next[si] = (f[:, 2] + table.load_n[si] > 0.0) & (ft2 <= cs * cs)
        f[:, :2] *= np.sqrt(np.minimum(1.0, cs * cs / (ft2 + 1e-300)))[:, None]
        f[:, 2] = cs
        f_new[si] = f
        return stuck_next

    def _collide(
        self,
        xk: np.ndarray,
        g: GripperPose,
        R: np.ndarray,
        grasp: _Grasp,
        table: _Table,
        f_new: np.ndarray,
        stuck_next: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, Touches]:
        """Jaws and box obstacles push free particles out along the SDF normal, the table last; pressed particles
        stay on the table and held ones at the TCP. Returns positions, the stuck set and what was touched."""
        r, attached = self.model.radius_m, grasp.attached
        free = ~attached
        pushed = np.zeros_like(attached)
        jaw_hit = jaw_candidates(xk, g.pos_m, R, g.width_m, free, r, self.tool)
        if jaw_hit is not None:
            idx = np.flatnonzero(jaw_hit)
            sub = xk[idx]
            on_tab = sub[:, 2] <= r[idx] + 1e-3
            for box in finger_boxes(g.pos_m, g.quat_wxyz, g.width_m, self.tool):
                sub, _ = push_out(sub, r[idx], box, np.ones(len(idx), bool), on_tab)
            jaw_hit[idx] = np.any(sub != xk[idx], axis=1)
            xk[idx] = sub
            pushed |= jaw_hit
        for k, box in self._obstacles:
            bottom = self.loads.bottom_z_m.get(k)
            # An object the rope runs under rests on it: at table level the rope passes beneath it, not into it.
            mask = free if bottom is None else free & (xk[:, 2] > bottom + 2 * r)
            xk, hit = push_out(xk, r, box, mask)
            pushed |= hit
        contact = xk[:, 2] < r
        xk[contact, 2] = r[contact]
        if self.loads.holders:
            pressed = table.load_n > 0  # a resting object keeps the particles it rests on down on the table
            xk[pressed, 2] = r[pressed]
            if table.any:  # a pressed particle that friction brought to rest within its cone sticks again
                inner = table.touch & (np.einsum("ij,ij->i", f_new[:, :2], f_new[:, :2]) < 0.98 * table.cap2)
                stuck_next |= pressed & inner
            stuck_next &= pressed & ~pushed
        if grasp.any:
            xk[attached] = g.pos_m + grasp.offsets_tcp_m[attached] @ R.T
        return xk, stuck_next, Touches(table=contact | table.touch, jaws=jaw_hit, held=attached)
