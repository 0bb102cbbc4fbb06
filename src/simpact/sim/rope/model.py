"""The discrete rope: particles, material weights and the prefactored projective-dynamics system.

All ropes of a scene are stacked into one particle array. Consecutive particles of the same rope are
joined by a stretch constraint; each interior particle carries a bending constraint on the discrete
Laplacian ``x[i-1] - 2 x[i] + x[i+1]`` (rest shape straight). Between two ropes the "edge" and the
bending triplets that straddle them get weight 0, so one banded system (half-bandwidth 2) serves every
rope and the matrix stays block diagonal: each rope is solved independently, with one factorization.

Material mapping (derivation in docs/rope.md): cross-section ``A = pi r^2``, second moment
``I = pi r^4 / 4``; stretch weight ``w_e = E A / l_e`` (energy ``EA/(2 l) (|e| - l)^2`` of an elastic bar),
bending weight ``w_b = E I / l^3`` (energy ``EI/(2 l) theta^2`` with ``|Laplacian| ~ l theta``); particle
mass ``rho A`` times half the adjacent segment lengths, or the scene's ``total_mass_kg`` spread the same way.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import lapack

from simpact.core.scene import DeformableObject
from simpact.errors import ConfigError, SimulationError


@dataclass(frozen=True, eq=False)
class RopeModel:
    """Per-particle and per-constraint data of every rope in a scene (rest state, SI units)."""

    names: tuple[str, ...]
    slices: tuple[slice, ...]  # particle range of each rope in the stacked arrays
    x0_m: np.ndarray  # (N, 3) initial positions
    mass_kg: np.ndarray  # (N,)
    radius_m: np.ndarray  # (N,)
    friction: np.ndarray  # (N,) Coulomb coefficient against table, jaws and obstacles
    damping_per_s: np.ndarray  # (N,) mass-proportional velocity damping rate
    rest_len_m: np.ndarray  # (N-1,) rest length of the edge i -> i+1 (arbitrary where inactive)
    w_stretch: np.ndarray  # (N-1,) stretch weight, 0 on edges between two ropes
    w_bend: np.ndarray  # (N-2,) bending weight of triplet (i, i+1, i+2), 0 across ropes

    @property
    def n(self) -> int:
        return len(self.mass_kg)

    @classmethod
    def from_deformables(
        cls,
        ropes: tuple[DeformableObject, ...],
        stretch_scale: float = 1.0,
        bending_scale: float = 1.0,
        damping_per_s: float = 0.0,
    ) -> RopeModel:
        if not ropes:
            raise ConfigError("the rope simulator needs at least one deformable with solver='pd' in the scene")
        xs, ms, rs, mus, ds, ls, ws, wb, slices = [], [], [], [], [], [], [], [], []
        start = 0
        for k, rope in enumerate(ropes):
            P = rope.points  # (n, 3)
            seg = np.linalg.norm(np.diff(P, axis=0), axis=1)
            if np.any(seg < 1e-6):
                raise ConfigError(f"rope '{rope.name}' has coincident consecutive particles; resample its centreline")
            mat = rope.material
            r = rope.radius_m
            area, inertia = np.pi * r * r, np.pi * r**4 / 4.0
            half = np.zeros(len(P))
            half[:-1] += seg / 2
            half[1:] += seg / 2
            mass = mat.density_kg_m3 * area * half
            if rope.total_mass_kg is not None:
                mass = rope.total_mass_kg * half / half.sum()
            lbar = 0.5 * (seg[:-1] + seg[1:])
            xs.append(P)
            ms.append(mass)
            rs.append(np.full(len(P), r))
            mus.append(np.full(len(P), mat.friction))
            ds.append(np.full(len(P), damping_per_s + mat.damping))
            if k > 0:  # the inactive link from the previous rope's last particle, and two bending triplets
                ls.append([1.0])
                ws.append([0.0])
                wb.append([0.0, 0.0])
            ls.append(seg)
            ws.append(stretch_scale * mat.youngs_modulus_pa * area / seg)
            wb.append(bending_scale * mat.youngs_modulus_pa * inertia / lbar**3)
            slices.append(slice(start, start + len(P)))
            start += len(P)
        cat = np.concatenate
        return cls(
            names=tuple(r.name for r in ropes),
            slices=tuple(slices),
            x0_m=cat(xs).astype(float),
            mass_kg=cat(ms),
            radius_m=cat(rs),
            friction=cat(mus),
            damping_per_s=cat(ds),
            rest_len_m=cat(ls).astype(float),
            w_stretch=cat(ws).astype(float),
            w_bend=cat(wb).astype(float) if sum(len(b) for b in wb) else np.zeros(0),
        )

    def system_bands(self, dt_s: float) -> np.ndarray:
        """Lower band storage (3, N) of ``M/h^2 + sum_e w_e A_e^T A_e + sum_b w_b B_b^T B_b``."""
        n = self.n
        ab = np.zeros((3, n))
        ab[0] = self.mass_kg / dt_s**2
        w = self.w_stretch  # A_e = [-1, +1] on (i, i+1)
        ab[0, :-1] += w
        ab[0, 1:] += w
        ab[1, :-1] -= w
        if n >= 3:  # B_b = [1, -2, 1] on (i, i+1, i+2)
            b = self.w_bend
            ab[0, :-2] += b
            ab[0, 1:-1] += 4 * b
            ab[0, 2:] += b
            ab[1, :-2] -= 2 * b
            ab[1, 1:-1] -= 2 * b
            ab[2, :-2] += b
        return ab

    def elastic_energy_j(self, x: np.ndarray) -> float:
        """Stretch plus bending energy of positions ``x`` (N, 3) under this model's weights."""
        e = np.linalg.norm(np.diff(x, axis=0), axis=1)
        es = 0.5 * float(np.sum(self.w_stretch * (e - self.rest_len_m) ** 2))
        if self.n < 3:
            return es
        lap = x[:-2] - 2 * x[1:-1] + x[2:]
        return es + 0.5 * float(np.sum(self.w_bend * np.einsum("ij,ij->i", lap, lap)))


def dense_from_bands(ab: np.ndarray) -> np.ndarray:
    """The symmetric matrix (N, N) stored in lower band storage ``ab`` (3, N)."""
    n = ab.shape[1]
    Q = np.diag(ab[0])
    for k in (1, 2):
        i = np.arange(n - k)
        Q[i + k, i] = Q[i, i + k] = ab[k, : n - k]
    return Q


def banded_rows(ab: np.ndarray, x: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Rows ``rows`` of ``Q @ x`` (len(rows), 3) for the symmetric matrix ``Q`` in lower band storage ``ab`` (3, N)."""
    n = ab.shape[1]
    out = ab[0, rows][:, None] * x[rows]
    for k in (1, 2):
        up = rows + k < n  # Q[i, i + k] = ab[k, i]
        out[up] += ab[k, rows[up]][:, None] * x[rows[up] + k]
        dn = rows - k >= 0  # Q[i, i - k] = ab[k, i - k]
        out[dn] += ab[k, rows[dn] - k][:, None] * x[rows[dn] - k]
    return out


def banded_matvec(ab: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``Q @ x`` for the symmetric matrix ``Q`` in lower band storage ``ab`` (3, N); ``x`` is (N, 3)."""
    y = ab[0][:, None] * x
    for k in (1, 2):
        d = ab[k, :-k][:, None]
        y[:-k] += d * x[k:]
        y[k:] += d * x[:-k]
    return y


DENSE_GAIN_MAX_PARTICLES = 160  # above this the banded solve per iteration is cheaper than a dense product


class BandedSolver:
    """Cholesky factor of the banded system with some rows pinned (kinematic particles), reused every solve."""

    def __init__(self, ab: np.ndarray, pinned: np.ndarray):
        self.ab = ab
        self.pinned = np.asarray(pinned, bool)
        m = ab.copy()
        if self.pinned.any():
            # Pinned rows/columns become identity: the free block is the matrix restricted to free dofs.
            p = self.pinned
            m[0, p] = 1.0
            for k in (1, 2):
                # column j couples to row j+k: zero if either end is pinned
                kill = p[:-k] | p[k:]
                m[k, :-k][kill] = 0.0
        c, info = lapack.dpbtrf(m, lower=1)
        if info != 0:
            raise SimulationError(
                f"the rope system matrix is not positive definite (LAPACK info {info}); "
                "check the rope's mass (density, radius) and the time step"
            )
        self.factor = c
        n = ab.shape[1]
        self.gain = self.compliance = self.gain_compliance = None
        if n <= DENSE_GAIN_MAX_PARTICLES:
            # compliance = Q'^-1 (free rows and columns, pinned ones 0) and gain = Q'^-1 A^T: the global step
            # becomes x = x_inertial + gain @ p + compliance @ f for projections p and forces f, small GEMMs per
            # iteration instead of a scatter and a banded solve (Python overhead dominates at this size).
            eye = np.eye(n)
            eye[self.pinned] = 0.0
            self.compliance = np.ascontiguousarray(self.solve(eye))
            at = np.zeros((n, n - 1))
            e = np.arange(n - 1)
            at[e + 1, e] = 1.0
            at[e, e] = -1.0
            at[self.pinned] = 0.0
            self.gain = np.ascontiguousarray(self.compliance @ at)
            self.gain_compliance = np.ascontiguousarray(np.hstack([self.gain, self.compliance]))  # (N, 2N - 1)

    def pinned_offset(self, x_pinned: np.ndarray) -> np.ndarray:
        """``-Q[:, pinned] @ x_pinned`` (N, 3): the pinned particles' pull on the free ones (pinned rows 0)."""
        xp = np.where(self.pinned[:, None], x_pinned, 0.0)
        out = -banded_matvec(self.ab, xp)
        out[self.pinned] = 0.0
        return out

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """The pinned system's solution (N, 3) for right-hand side ``rhs`` (N, 3), by the stored factor."""
        x, info = lapack.dpbtrs(self.factor, rhs, lower=1)
        return x


class SolverCache:
    """The banded system factored once per pinned set: refactored only when the kinematic particles change."""

    MAX_ENTRIES = 64  # past this the cache starts afresh (a long rollout regrasping many times)

    def __init__(self, ab: np.ndarray):
        self.ab = ab
        self._solvers: dict[bytes, BandedSolver] = {}

    def get(self, pinned: np.ndarray) -> BandedSolver:
        """The solver with rows ``pinned`` (N,) bool eliminated, factored on first use."""
        key = pinned.tobytes()
        s = self._solvers.get(key)
        if s is None:
            if len(self._solvers) > self.MAX_ENTRIES:
                self._solvers.clear()
            s = self._solvers[key] = BandedSolver(self.ab, pinned)
        return s
