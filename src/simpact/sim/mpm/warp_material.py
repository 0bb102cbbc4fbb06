"""The MPM constitutive update on a Warp device: Kirchhoff stress, the return mapping, warm-started eigenpairs.

Materials are fixed-corotated elastic (jelly, foam) or Hencky-strain elastoplastic with a von Mises (plasticine,
metal) or Drucker-Prager (sand) return mapping, as in ``numpy_reference`` (docs/mpm.md). G2P needs one
decomposition of each trial deformation gradient a substep; ``elastic_update`` takes it from last substep's
eigenvectors refined by Jacobi rotations when it can, a third of an SVD's cost, and from an SVD otherwise.
"""

from __future__ import annotations

import numpy as np

from simpact.sim.mpm.warp_types import Particles, wp

SIGMA_MIN = 1e-4
LOG_SIGMA_MIN = float(np.log(SIGMA_MIN))
JACOBI_TOL = 1.0e-6  # off-diagonal of U^T b U, relative to its trace, below which the warm eigenpairs are used


@wp.func
def kirchhoff_stress(F: wp.mat33, model: int, mu: float, lam: float):
    U, s, V = wp.svd3(F)
    if model == 0:
        R = U * wp.transpose(V)
        J = s[0] * s[1] * s[2]
        return 2.0 * mu * (F - R) * wp.transpose(F) + lam * (J - 1.0) * J * wp.identity(n=3, dtype=float)
    e = wp.vec3(wp.log(wp.max(s[0], SIGMA_MIN)), wp.log(wp.max(s[1], SIGMA_MIN)), wp.log(wp.max(s[2], SIGMA_MIN)))
    tr = e[0] + e[1] + e[2]
    d = wp.vec3(2.0 * mu * e[0] + lam * tr, 2.0 * mu * e[1] + lam * tr, 2.0 * mu * e[2] + lam * tr)
    return U * wp.diag(d) * wp.transpose(U)


@wp.func
def hencky_projection(e: wp.vec3, model: int, mu: float, lam: float, tau_y: float, alpha: float):
    """The return mapping on principal Hencky strains ``e``: (projected strains, plastic increment)."""
    tr = e[0] + e[1] + e[2]
    dev = e - wp.vec3(tr / 3.0)
    dn = wp.length(dev)
    dirn = dev / wp.max(dn, 1e-20)
    dgamma = 0.0
    ne = e
    if model == 1:
        g = dn - wp.sqrt(2.0 / 3.0) * tau_y / (2.0 * mu)
        if g > 0.0:
            ne = e - g * dirn
            dgamma = g
    else:
        if tr >= 0.0:
            ne = wp.vec3(0.0)
            dgamma = wp.length(e)
        else:
            g = dn + (3.0 * lam + 2.0 * mu) / (2.0 * mu) * tr * alpha
            if g > 0.0:
                ne = e - g * dirn
                dgamma = g
    return ne, dgamma


@wp.func
def hencky_stress(U: wp.mat33, e: wp.vec3, mu: float, lam: float):
    tr = e[0] + e[1] + e[2]
    d = wp.vec3(2.0 * mu * e[0] + lam * tr, 2.0 * mu * e[1] + lam * tr, 2.0 * mu * e[2] + lam * tr)
    return U * wp.diag(d) * wp.transpose(U)


@wp.func
def elastic_response(F: wp.mat33, model: int, mu: float, lam: float, tau_y: float, alpha: float):
    """Return mapping of the trial elastic F (Hencky strain) and the Kirchhoff stress of its result, from one SVD:
    (F_elastic, plastic increment, stress, U). The projected F keeps the trial's singular vectors, so the stress
    needs no second SVD (``kirchhoff_stress`` of the result gives the same, up to round-off)."""
    U, s, V = wp.svd3(F)
    if model == 0:
        R = U * wp.transpose(V)
        J = s[0] * s[1] * s[2]
        tau = 2.0 * mu * (F - R) * wp.transpose(F) + lam * (J - 1.0) * J * wp.identity(n=3, dtype=float)
        return F, 0.0, tau, U
    e = wp.vec3(wp.log(wp.max(s[0], SIGMA_MIN)), wp.log(wp.max(s[1], SIGMA_MIN)), wp.log(wp.max(s[2], SIGMA_MIN)))
    ne, dgamma = hencky_projection(e, model, mu, lam, tau_y, alpha)
    Fe = F
    smin = wp.min(s[0], wp.min(s[1], s[2]))
    if smin < SIGMA_MIN or dgamma > 0.0:
        Fe = U * wp.diag(wp.vec3(wp.exp(ne[0]), wp.exp(ne[1]), wp.exp(ne[2]))) * wp.transpose(V)
        # The stress of the projected F: its singular values are exp(ne), clamped as kirchhoff_stress clamps.
        e = wp.vec3(wp.max(ne[0], LOG_SIGMA_MIN), wp.max(ne[1], LOG_SIGMA_MIN), wp.max(ne[2], LOG_SIGMA_MIN))
    return Fe, dgamma, hencky_stress(U, e, mu, lam), U


@wp.func
def jacobi_rotation(S: wp.mat33, U: wp.mat33, p: int, q: int, r: int):
    """One exact Jacobi rotation zeroing S[p, q] of the symmetric S; the rotation is accumulated into U's columns."""
    apq = S[p, q]
    if wp.abs(apq) > 1.0e-30:
        theta = (S[q, q] - S[p, p]) / (2.0 * apq)
        t = wp.where(theta >= 0.0, 1.0, -1.0) / (wp.abs(theta) + wp.sqrt(theta * theta + 1.0))
        c = 1.0 / wp.sqrt(t * t + 1.0)
        sn = t * c
        arp = S[r, p]
        arq = S[r, q]
        S[p, p] = S[p, p] - t * apq
        S[q, q] = S[q, q] + t * apq
        S[p, q] = 0.0
        S[q, p] = 0.0
        S[r, p] = c * arp - sn * arq
        S[p, r] = S[r, p]
        S[r, q] = sn * arp + c * arq
        S[q, r] = S[r, q]
        for k in range(3):
            ukp = U[k, p]
            ukq = U[k, q]
            U[k, p] = c * ukp - sn * ukq
            U[k, q] = sn * ukp + c * ukq
    return S, U


@wp.func
def elastic_response_warm(F: wp.mat33, Uw: wp.mat33, model: int, mu: float, lam: float, tau_y: float, alpha: float):
    """``elastic_response`` from the eigenvectors of b = F F^T (F's left singular vectors), refined from the last
    substep's ``Uw`` by Jacobi sweeps: F changes little in a substep, so one sweep (three rotations) usually
    brings b's off-diagonal below JACOBI_TOL, at a third of an SVD's cost. When it does not after two sweeps,
    or F is inverted or nearly singular, or the material is fixed-corotated, the SVD path is taken."""
    if model != 0 and wp.determinant(F) > 0.0:
        G = wp.transpose(Uw) * F
        S = G * wp.transpose(G)  # U^T b U, nearly diagonal
        U = Uw
        for _sweep in range(2):
            S, U = jacobi_rotation(S, U, 0, 1, 2)
            S, U = jacobi_rotation(S, U, 1, 2, 0)
            S, U = jacobi_rotation(S, U, 0, 2, 1)
            off = wp.max(wp.abs(S[0, 1]), wp.max(wp.abs(S[1, 2]), wp.abs(S[0, 2])))
            dmin = wp.min(S[0, 0], wp.min(S[1, 1], S[2, 2]))
            if off <= JACOBI_TOL * (S[0, 0] + S[1, 1] + S[2, 2]) and dmin >= 4.0 * SIGMA_MIN * SIGMA_MIN:
                # Re-orthonormalize (round-off accumulates over many substeps) and finish from b's eigenpairs.
                u0 = wp.normalize(wp.vec3(U[0, 0], U[1, 0], U[2, 0]))
                u1 = wp.vec3(U[0, 1], U[1, 1], U[2, 1])
                u1 = wp.normalize(u1 - wp.dot(u0, u1) * u0)
                u2 = wp.cross(u0, u1)
                U = wp.matrix_from_cols(u0, u1, u2)
                e = wp.vec3(0.5 * wp.log(S[0, 0]), 0.5 * wp.log(S[1, 1]), 0.5 * wp.log(S[2, 2]))
                ne, dgamma = hencky_projection(e, model, mu, lam, tau_y, alpha)
                Fe = F
                if dgamma > 0.0:
                    # U diag(exp(ne)) V^T with V^T = diag(1 / sigma) U^T F.
                    k = wp.vec3(wp.exp(ne[0] - e[0]), wp.exp(ne[1] - e[1]), wp.exp(ne[2] - e[2]))
                    Fe = U * wp.diag(k) * wp.transpose(U) * F
                    e = wp.vec3(
                        wp.max(ne[0], LOG_SIGMA_MIN), wp.max(ne[1], LOG_SIGMA_MIN), wp.max(ne[2], LOG_SIGMA_MIN)
                    )
                return Fe, dgamma, hencky_stress(U, e, mu, lam), U
    return elastic_response(F, model, mu, lam, tau_y, alpha)


@wp.func
def elastic_update(F: wp.mat33, P: Particles, t: int, warm: int):
    """Particle ``t``'s ``elastic_response`` of the trial ``F``, warm-started from its last eigenvectors when
    ``warm`` is set: (F_elastic, plastic increment, stress, U)."""
    if warm != 0:
        return elastic_response_warm(F, P.Uw[t], P.model[t], P.mu[t], P.lam[t], P.tau_y[t], P.alpha[t])
    return elastic_response(F, P.model[t], P.mu[t], P.lam[t], P.tau_y[t], P.alpha[t])
