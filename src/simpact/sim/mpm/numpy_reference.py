"""The MLS-MPM substep in plain numpy (float64), vectorized over particles and grid nodes.

An independent reference for the Warp solver (tests compare the two) and the numpy peer in the benchmark.
It implements exactly the discrete scheme of ``warp_solver`` (docs/mpm.md): quadratic B-splines, MLS/APIC
transfer, Kirchhoff stress from the elastic deformation gradient, grid boundary conditions with Coulomb
friction, a particle-level push-out from colliders, and return mapping in G2P.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from simpact.sim.mpm.problem import (
    DRUCKER_PRAGER,
    FIXED_COROTATED,
    VON_MISES,
    Grid,
    Problem,
    table_node_layer,
)

OFFSETS = np.array(list(itertools.product(range(3), repeat=3)), dtype=np.int64)  # (27, 3)
SIGMA_MIN = 1e-4


@dataclass(frozen=True, eq=False)
class ToolFrame:
    """Colliders moving with constant velocity over one frame (K boxes; rotation fixed within the frame)."""

    center_m: np.ndarray  # (K, 3) at the frame's start
    R_world_box: np.ndarray  # (K, 3, 3)
    half_extents_m: np.ndarray  # (K, 3)
    vel_m_s: np.ndarray  # (K, 3)
    omega_rad_s: np.ndarray  # (K, 3) about each box centre
    friction: np.ndarray  # (K,)
    inner_face: np.ndarray  # (K,) int, see ``Box.inner_face``

    @classmethod
    def empty(cls) -> ToolFrame:
        z = np.zeros((0, 3))
        return cls(z, np.zeros((0, 3, 3)), z, z, z, np.zeros(0), np.zeros(0, np.int32))

    @classmethod
    def static(cls, boxes) -> ToolFrame:
        if not boxes:
            return cls.empty()
        k = len(boxes)
        return cls(
            np.array([b.center_m for b in boxes]),
            np.array([b.R_world_box for b in boxes]),
            np.array([b.half_extents_m for b in boxes]),
            np.zeros((k, 3)),
            np.zeros((k, 3)),
            np.array([b.friction for b in boxes], float),
            np.array([b.inner_face for b in boxes], np.int32),
        )


def box_sdf_normal(p: np.ndarray, c: np.ndarray, R: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance (M,) and outward world normal (M, 3) of points (M, 3) to one oriented box."""
    local = (p - c) @ R
    q = np.abs(local) - h
    qp = np.maximum(q, 0.0)
    outside = np.linalg.norm(qp, axis=1)
    d = outside + np.minimum(q.max(axis=1), 0.0)
    sgn = np.where(local >= 0, 1.0, -1.0)
    n_out = qp * sgn
    ax = np.argmax(q, axis=1)
    n_in = np.zeros_like(local)
    n_in[np.arange(len(p)), ax] = sgn[np.arange(len(p)), ax]
    n = np.where((outside > 0)[:, None], n_out, n_in)
    n = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    return d, n @ R.T


def collide(v: np.ndarray, vb: np.ndarray, n: np.ndarray, mu) -> np.ndarray:
    """Velocities after a frictional contact with a body moving at vb (all (M, 3)); separating ones pass."""
    vr = v - vb
    vn = np.sum(vr * n, axis=1)
    vt = vr - vn[:, None] * n
    tn = np.linalg.norm(vt, axis=1)
    scale = np.where(tn + mu * vn > 0, 1.0 + mu * vn / np.maximum(tn, 1e-20), 0.0)
    out = vb + vt * scale[:, None]
    return np.where((vn < 0)[:, None], out, v)


def push_out(p_old: np.ndarray, p: np.ndarray, c_old, c, R, h) -> np.ndarray:
    """Particles (M, 3) that ended inside the box leave through the face they entered by (or the nearest)."""
    local = (p - c) @ R
    q = np.abs(local) - h
    inside = q.max(axis=1) < 0
    if not np.any(inside):
        return p
    lo = (p_old[inside] - c_old) @ R
    qo = np.abs(lo) - h
    was_out = qo.max(axis=1) >= 0
    ref = np.where(was_out[:, None], lo, local[inside])
    qq = np.where(was_out[:, None], qo, q[inside])
    a = np.argmax(qq, axis=1)
    li = local[inside]
    r = np.arange(len(a))
    li[r, a] = np.where(ref[r, a] >= 0, h[a], -h[a])
    out = p.copy()
    out[inside] = c + li @ R.T
    return out


def svd_rot(F: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """F = U diag(s) V^T with U, V proper rotations and s[..., 2] carrying det(F)'s sign (as wp.svd3)."""
    U, s, Vt = np.linalg.svd(F)
    V = np.transpose(Vt, (0, 2, 1)).copy()
    s = s.copy()
    for M in (U, V):
        neg = np.linalg.det(M) < 0
        M[neg, :, 2] *= -1
        s[neg, 2] *= -1
    return U, s, V


class NumpyMPM:
    """State arrays plus substeps on one grid. Same interface as ``WarpMPM``."""

    name = "numpy"

    def __init__(self, problem: Problem, grid: Grid):
        self.p = problem
        self.g = grid
        self.n_nodes = int(np.prod(grid.shape))
        self.static = ToolFrame.static(problem.static_boxes)
        ii, jj, kk = np.meshgrid(*[np.arange(n) for n in grid.shape], indexing="ij")
        self.node_idx = np.stack([ii.ravel(), jj.ravel(), kk.ravel()], axis=1)  # (nodes, 3)
        self.node_x = grid.origin_m + grid.dx_m * self.node_idx
        self.grid_m = np.zeros(self.n_nodes)
        self.grid_mv = np.zeros((self.n_nodes, 3))
        self.grid_v = np.zeros((self.n_nodes, 3))
        self.bad = 0
        self.vmax = 0.0

    # --- state ------------------------------------------------------------------------------------------
    def set_state(self, x, v, C, F, plastic) -> None:
        self.x, self.v, self.C, self.F = (np.array(a, float) for a in (x, v, C, F))
        self.plastic = np.array(plastic, float)
        self.tau = self._stress(self.F)
        self.bad = 0

    def get_state(self) -> dict[str, np.ndarray]:
        return {
            "x": self.x.copy(),
            "v": self.v.copy(),
            "C": self.C.copy(),
            "F": self.F.copy(),
            "plastic": self.plastic.copy(),
        }

    def positions(self) -> np.ndarray:
        return self.x.copy()

    def bad_count(self) -> int:
        return int(self.bad)

    def max_speed_since(self, reset: bool = True) -> float:
        """The largest particle speed (m/s) of the substeps run since the last reset."""
        out = self.vmax
        if reset:
            self.vmax = 0.0
        return out

    # --- constitutive models ----------------------------------------------------------------------------
    def _stress(self, F: np.ndarray) -> np.ndarray:
        p = self.p
        U, s, V = svd_rot(F)
        mu, lam = p.mu_pa, p.lam_pa
        tau = np.zeros_like(F)
        fc = p.model == FIXED_COROTATED
        if np.any(fc):
            R = U[fc] @ np.transpose(V[fc], (0, 2, 1))
            J = np.prod(s[fc], axis=1)
            Ff = F[fc]
            tau[fc] = 2 * mu[fc, None, None] * (Ff - R) @ np.transpose(Ff, (0, 2, 1)) + (lam[fc] * (J - 1) * J)[
                :, None, None
            ] * np.eye(3)
        hk = ~fc
        if np.any(hk):
            eps = np.log(np.maximum(s[hk], SIGMA_MIN))
            d = 2 * mu[hk, None] * eps + (lam[hk] * eps.sum(axis=1))[:, None]
            Uh = U[hk]
            tau[hk] = (Uh * d[:, None, :]) @ np.transpose(Uh, (0, 2, 1))
        return tau

    def _plasticity(self, F: np.ndarray) -> np.ndarray:
        p = self.p
        hk = p.model != FIXED_COROTATED
        if not np.any(hk):
            return F
        U, s, V = svd_rot(F[hk])
        eps = np.log(np.maximum(s, SIGMA_MIN))
        mu, lam = p.mu_pa[hk], p.lam_pa[hk]
        model = p.model[hk]
        tr = eps.sum(axis=1)
        dev = eps - tr[:, None] / 3
        dn = np.linalg.norm(dev, axis=1)
        dirn = dev / np.maximum(dn, 1e-20)[:, None]
        dgamma = np.zeros(len(eps))
        new = eps.copy()
        vm = model == VON_MISES
        g = dn - np.sqrt(2 / 3) * p.yield_pa[hk] / (2 * mu)
        yv = vm & (g > 0)
        new[yv] = eps[yv] - g[yv, None] * dirn[yv]
        dgamma[yv] = g[yv]
        dp = model == DRUCKER_PRAGER
        tip = dp & (tr >= 0)
        new[tip] = 0.0
        dgamma[tip] = np.linalg.norm(eps[tip], axis=1)
        gd = dn + (3 * lam + 2 * mu) / (2 * mu) * tr * p.dp_alpha[hk]
        cone = dp & (tr < 0) & (gd > 0)
        new[cone] = eps[cone] - gd[cone, None] * dirn[cone]
        dgamma[cone] = gd[cone]
        changed = (s.min(axis=1) < SIGMA_MIN) | (dgamma > 0)
        Fh = F[hk].copy()
        Fn = (U * np.exp(new)[:, None, :]) @ np.transpose(V, (0, 2, 1))
        Fh[changed] = Fn[changed]
        out = F.copy()
        out[hk] = Fh
        pl = self.plastic[hk]
        pl += dgamma
        self.plastic[hk] = pl
        return out

    # --- transfers --------------------------------------------------------------------------------------
    def _stencil(self, x: np.ndarray):
        g = self.g
        X = (x - g.origin_m) / g.dx_m
        X = np.clip(X, 0.5 + 1e-4, np.array(g.shape) - 1.5 - 1e-4)
        base = np.floor(X - 0.5).astype(np.int64)
        fx = X - base
        w = np.stack([0.5 * (1.5 - fx) ** 2, 0.75 - (fx - 1.0) ** 2, 0.5 * (fx - 0.5) ** 2])  # (3, N, 3)
        nx, ny, nz = g.shape
        W = w[OFFSETS[:, 0], :, 0] * w[OFFSETS[:, 1], :, 1] * w[OFFSETS[:, 2], :, 2]  # (27, N)
        node = base[None, :, :] + OFFSETS[:, None, :]  # (27, N, 3)
        flat = (node[..., 0] * ny + node[..., 1]) * nz + node[..., 2]
        dpos = (OFFSETS[:, None, :] - fx[None, :, :]) * g.dx_m  # (27, N, 3)
        return W, flat, dpos

    def p2g(self, dt: float) -> None:
        p, g = self.p, self.g
        W, flat, dpos = self._stencil(self.x)
        affine = -dt * p.vol_m3[:, None, None] * 4 / g.dx_m**2 * self.tau + p.mass_kg[:, None, None] * self.C
        mv = p.mass_kg[:, None] * self.v
        contrib = mv[None] + np.einsum("nij,knj->kni", affine, dpos)  # (27, N, 3)
        f = flat.ravel()
        self.grid_m += np.bincount(f, (W * p.mass_kg[None]).ravel(), self.n_nodes)
        for a in range(3):
            self.grid_mv[:, a] += np.bincount(f, (W * contrib[..., a]).ravel(), self.n_nodes)

    def grid_update(self, dt: float, tools: ToolFrame, tau_s: float) -> None:
        p, g = self.p, self.g
        act = self.grid_m > 0
        v = np.zeros_like(self.grid_mv)
        v[act] = self.grid_mv[act] / self.grid_m[act, None] + dt * p.gravity_m_s2
        if p.damping_per_s > 0:
            v *= np.exp(-p.damping_per_s * dt)
        idx = np.nonzero(act)[0]
        va, xa = v[idx], self.node_x[idx]
        if p.table:
            hit = self.node_idx[idx, 2] <= table_node_layer(g)  # the node layer z = 0 and those below it
            n = np.tile([0.0, 0.0, 1.0], (hit.sum(), 1))
            va[hit] = collide(va[hit], np.zeros_like(n), n, p.table_friction)
        for frame, moving in ((self.static, False), (tools, True)):
            for b in range(len(frame.friction)):
                c = frame.center_m[b] + (frame.vel_m_s[b] * tau_s if moving else 0.0)
                hg = np.maximum(frame.half_extents_m[b], 0.5 * g.dx_m)  # thin plates: >= one cell for the grid
                d, n = box_sdf_normal(xa, c, frame.R_world_box[b], hg)
                face = int(frame.inner_face[b])
                if face >= 0:
                    n = np.where((d < 0)[:, None], frame.R_world_box[b][:, face // 2] * (1.0 if face % 2 else -1.0), n)
                hit = d < 0.25 * g.dx_m
                if not np.any(hit):
                    continue
                vb = frame.vel_m_s[b] + np.cross(frame.omega_rad_s[b], xa[hit] - c)
                va[hit] = collide(va[hit], vb, n[hit], frame.friction[b])
        ni = self.node_idx[idx]
        hi = np.array(g.shape) - 3
        va = np.where((ni < 2) & (va < 0), 0.0, va)
        va = np.where((ni > hi) & (va > 0), 0.0, va)
        v[idx] = va
        self.grid_v = v
        self.grid_m = np.zeros(self.n_nodes)
        self.grid_mv = np.zeros((self.n_nodes, 3))

    def g2p(self, dt: float, tools: ToolFrame, tau_s: float) -> None:
        p, g = self.p, self.g
        W, flat, dpos = self._stencil(self.x)
        gv = self.grid_v[flat]  # (27, N, 3)
        v = np.einsum("kn,kni->ni", W, gv)
        C = 4 / g.dx_m**2 * np.einsum("kn,kni,knj->nij", W, gv, dpos)
        x = self.x + dt * v
        F = (np.eye(3) + dt * C) @ self.F
        self.F = self._plasticity(F)
        self.tau = self._stress(self.F)
        if p.table:
            below = x[:, 2] < 0.0
            if np.any(below):
                vb = v[below]
                vn = np.maximum(-vb[:, 2], 0.0) - x[below, 2] / dt
                tn = np.linalg.norm(vb[:, :2], axis=1)
                scale = np.where(tn > 0, np.maximum(0.0, 1.0 - p.table_friction * vn / np.maximum(tn, 1e-20)), 0.0)
                vb[:, :2] *= scale[:, None]
                vb[:, 2] = np.maximum(vb[:, 2], 0.0)
                v[below] = vb
                xb = self.x[below] + dt * vb
                xb[:, 2] = 0.0
                x[below] = xb
        for frame, moving in ((self.static, False), (tools, True)):
            for b in range(len(frame.friction)):
                c0 = frame.center_m[b] + (frame.vel_m_s[b] * tau_s if moving else 0.0)
                c1 = frame.center_m[b] + (frame.vel_m_s[b] * (tau_s + dt) if moving else 0.0)
                x = push_out(self.x, x, c0, c1, frame.R_world_box[b], frame.half_extents_m[b])
        speed = np.linalg.norm(v, axis=1)
        bad = ~np.isfinite(x).all(axis=1) | ~(speed <= self.max_speed)
        self.bad += int(np.count_nonzero(bad))
        if not bad.all():
            self.vmax = max(self.vmax, float(speed[~bad].max()))
        self.x, self.v, self.C = x, v, C

    max_speed = 20.0

    def run(self, n_substeps: int, dt: float, tools: ToolFrame) -> None:
        """``n_substeps`` substeps with the tool frame starting at the current time."""
        for k in range(n_substeps):
            self.p2g(dt)
            self.grid_update(dt, tools, k * dt)
            self.g2p(dt, tools, k * dt)

    def grid_mass_after_p2g(self, dt: float) -> np.ndarray:
        """Grid node masses after one P2G from the current state (for the mass-conservation check)."""
        self.p2g(dt)
        m = self.grid_m.copy()
        self.grid_m[:] = 0
        self.grid_mv[:] = 0
        return m
