"""The MLS-MPM substep in Warp, device-agnostic (CPU or CUDA), in two launch layouts over the same functions.

Warp is imported when this module is imported, so only ``simpact.sim.mpm.simulator`` imports it, lazily.
The scheme matches ``numpy_reference`` line for line (docs/mpm.md). Per substep: P2G scatters mass and
MLS momentum (with the stress stored by the previous G2P); the grid update divides, adds gravity, applies
the table, the static boxes and the moving tool with Coulomb friction, and zeroes the scatter buffers for
the next substep; G2P gathers velocity and the affine matrix, advects, updates F, applies the return
mapping, computes the next stress (from the return mapping's one SVD) and pushes particles out of colliders.

Layouts (``WarpMPM(layout=...)``): "parallel" launches the three stages as one thread per particle or grid
node, every substep (the CUDA layout); "fused" runs a whole frame of substeps in one single-threaded launch
and updates only the grid nodes some particle's stencil touches (the CPU layout: Warp runs CPU kernels on one
thread, so three launches a substep cost more in Python than the kernels, and most nodes of the dense grid
are empty). Both give the same result up to float32 summation order. Only the divergence counter and the
frame's largest particle speed (two numbers) are read back, once per frame.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from simpact._optional import require
from simpact.errors import ConfigError
from simpact.sim.mpm.numpy_reference import ToolFrame
from simpact.sim.mpm.problem import Grid, Problem, table_node_layer

wp = require("warp", "the MPM simulator")
# Warp prints its banner and module loads to stdout, which would break `--json` output (one JSON object).
if hasattr(wp, "LOG_WARNING"):
    wp.config.log_level = wp.LOG_WARNING  # Warp >= 1.19; `quiet` is deprecated there and no longer silences
else:
    wp.config.quiet = True

SIGMA_MIN = 1e-4
LOG_SIGMA_MIN = float(np.log(SIGMA_MIN))
JACOBI_TOL = 1.0e-6  # off-diagonal of U^T b U, relative to its trace, below which the warm eigenpairs are used


@wp.func
def box_sdf(p: wp.vec3, c: wp.vec3, R: wp.mat33, h: wp.vec3):
    local = wp.transpose(R) * (p - c)
    q = wp.vec3(wp.abs(local[0]) - h[0], wp.abs(local[1]) - h[1], wp.abs(local[2]) - h[2])
    qp = wp.vec3(wp.max(q[0], 0.0), wp.max(q[1], 0.0), wp.max(q[2], 0.0))
    outside = wp.length(qp)
    qmax = wp.max(q[0], wp.max(q[1], q[2]))
    d = outside + wp.min(qmax, 0.0)
    sgn = wp.vec3(
        wp.where(local[0] >= 0.0, 1.0, -1.0), wp.where(local[1] >= 0.0, 1.0, -1.0), wp.where(local[2] >= 0.0, 1.0, -1.0)
    )
    n = wp.cw_mul(qp, sgn)
    if outside <= 0.0:
        n = wp.vec3(0.0)
        if q[0] >= q[1] and q[0] >= q[2]:
            n[0] = sgn[0]
        elif q[1] >= q[2]:
            n[1] = sgn[1]
        else:
            n[2] = sgn[2]
    n = wp.normalize(n)
    return d, R * n


@wp.func
def push_out(p_old: wp.vec3, p: wp.vec3, c_old: wp.vec3, c: wp.vec3, R: wp.mat33, h: wp.vec3):
    """Move a particle that ended inside a box back out through the face it entered by (the nearest face
    when it was already inside), so that thin moving jaws cannot be tunnelled through."""
    rel = p - c
    reach = h[0] + h[1] + h[2]
    if wp.dot(rel, rel) > reach * reach:  # beyond the half extents' sum from the centre: outside
        return p
    local = wp.transpose(R) * rel
    q = wp.vec3(wp.abs(local[0]) - h[0], wp.abs(local[1]) - h[1], wp.abs(local[2]) - h[2])
    if wp.max(q[0], wp.max(q[1], q[2])) >= 0.0:
        return p
    lo = wp.transpose(R) * (p_old - c_old)
    qo = wp.vec3(wp.abs(lo[0]) - h[0], wp.abs(lo[1]) - h[1], wp.abs(lo[2]) - h[2])
    ref = local
    qq = q
    if wp.max(qo[0], wp.max(qo[1], qo[2])) >= 0.0:
        ref = lo
        qq = qo
    a = 2
    if qq[0] >= qq[1] and qq[0] >= qq[2]:
        a = 0
    elif qq[1] >= qq[2]:
        a = 1
    local[a] = wp.where(ref[a] >= 0.0, h[a], -h[a])
    return c + R * local


@wp.func
def collide(v: wp.vec3, vb: wp.vec3, n: wp.vec3, mu: float):
    vr = v - vb
    vn = wp.dot(vr, n)
    if vn >= 0.0:
        return v
    vt = vr - vn * n
    tn = wp.length(vt)
    if tn + mu * vn <= 0.0:
        return vb
    return vb + vt * (1.0 + mu * vn / tn)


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
def stencil_base(p: wp.vec3, origin: wp.vec3, inv_dx: float, shape: wp.vec3i):
    X = (p - origin) * inv_dx
    for a in range(3):
        X[a] = wp.clamp(X[a], 0.5 + 1.0e-4, float(shape[a]) - 1.5 - 1.0e-4)
    base = wp.vec3i(int(wp.floor(X[0] - 0.5)), int(wp.floor(X[1] - 0.5)), int(wp.floor(X[2] - 0.5)))
    fx = X - wp.vec3(float(base[0]), float(base[1]), float(base[2]))
    return base, fx


@wp.func
def bspline_weights(fx: wp.vec3):
    """Rows: the quadratic B-spline weights of the 3 nodes, columns: the axes."""
    w0 = wp.vec3(
        0.5 * (1.5 - fx[0]) * (1.5 - fx[0]), 0.5 * (1.5 - fx[1]) * (1.5 - fx[1]), 0.5 * (1.5 - fx[2]) * (1.5 - fx[2])
    )
    w1 = wp.vec3(
        0.75 - (fx[0] - 1.0) * (fx[0] - 1.0), 0.75 - (fx[1] - 1.0) * (fx[1] - 1.0), 0.75 - (fx[2] - 1.0) * (fx[2] - 1.0)
    )
    w2 = wp.vec3(
        0.5 * (fx[0] - 0.5) * (fx[0] - 0.5), 0.5 * (fx[1] - 0.5) * (fx[1] - 0.5), 0.5 * (fx[2] - 0.5) * (fx[2] - 0.5)
    )
    return wp.mat33(w0[0], w0[1], w0[2], w1[0], w1[1], w1[2], w2[0], w2[1], w2[2])


@wp.func
def p2g_particle(
    p: wp.vec3,
    vp: wp.vec3,
    Cp: wp.mat33,
    taup: wp.mat33,
    m: float,
    volp: float,
    grid_m: wp.array3d(dtype=float),
    grid_mv: wp.array3d(dtype=wp.vec3),
    origin: wp.vec3,
    dx: float,
    dt: float,
    shape: wp.vec3i,
):
    """Scatter one particle's mass and MLS momentum (stress impulse included) to its 27 nodes."""
    inv_dx = 1.0 / dx
    base, fx = stencil_base(p, origin, inv_dx, shape)
    w = bspline_weights(fx)
    affine = taup * (-dt * volp * 4.0 * inv_dx * inv_dx) + m * Cp
    mv = m * vp
    for i in range(3):
        for j in range(3):
            for k in range(3):
                weight = w[i, 0] * w[j, 1] * w[k, 2]
                dpos = (wp.vec3(float(i), float(j), float(k)) - fx) * dx
                wp.atomic_add(grid_mv, base[0] + i, base[1] + j, base[2] + k, weight * (mv + affine * dpos))
                wp.atomic_add(grid_m, base[0] + i, base[1] + j, base[2] + k, weight * m)


@wp.func
def node_colliders(
    vel: wp.vec3,
    xi: wp.vec3,
    dx: float,
    tau_s: float,
    bc: wp.array(dtype=wp.vec3),
    bR: wp.array(dtype=wp.mat33),
    bh: wp.array(dtype=wp.vec3),
    bv: wp.array(dtype=wp.vec3),
    bw: wp.array(dtype=wp.vec3),
    bmu: wp.array(dtype=float),
    bface: wp.array(dtype=wp.int32),
):
    """A node's velocity after every box within a quarter cell of it (Coulomb friction, the box's motion)."""
    for b in range(bc.shape[0]):
        c = bc[b] + bv[b] * tau_s
        # Thin plates are at least one cell thick for the grid, so every crossing meets a node.
        hg = wp.vec3(wp.max(bh[b][0], 0.5 * dx), wp.max(bh[b][1], 0.5 * dx), wp.max(bh[b][2], 0.5 * dx))
        # A node farther from the centre than the half extents' sum plus a quarter cell is out of reach.
        reach = hg[0] + hg[1] + hg[2] + 0.25 * dx
        rel = xi - c
        if wp.dot(rel, rel) <= reach * reach:
            d, n = box_sdf(xi, c, bR[b], hg)
            face = bface[b]
            if face >= 0 and d < 0.0:
                sgn = wp.where(face % 2 == 1, 1.0, -1.0)
                n = sgn * wp.vec3(bR[b][0, face / 2], bR[b][1, face / 2], bR[b][2, face / 2])
            if d < 0.25 * dx:
                vb = bv[b] + wp.cross(bw[b], rel)
                vel = collide(vel, vb, n, bmu[b])
    return vel


@wp.func
def grid_node(
    i: int,
    j: int,
    k: int,
    grid_m: wp.array3d(dtype=float),
    grid_mv: wp.array3d(dtype=wp.vec3),
    grid_v: wp.array3d(dtype=wp.vec3),
    origin: wp.vec3,
    dx: float,
    dt: float,
    tau_s: float,
    gravity: wp.vec3,
    damp: float,
    table_k: int,
    table_mu: float,
    bc: wp.array(dtype=wp.vec3),
    bR: wp.array(dtype=wp.mat33),
    bh: wp.array(dtype=wp.vec3),
    bv: wp.array(dtype=wp.vec3),
    bw: wp.array(dtype=wp.vec3),
    bmu: wp.array(dtype=float),
    bface: wp.array(dtype=wp.int32),
    shape: wp.vec3i,
):
    """One node: momentum to velocity, gravity, damping, the table and the colliders, the grid's walls; then
    the node's scatter buffers are zeroed for the next substep."""
    m = grid_m[i, j, k]
    vel = wp.vec3(0.0)
    if m > 0.0:
        vel = (grid_mv[i, j, k] / m + dt * gravity) * damp
        xi = origin + dx * wp.vec3(float(i), float(j), float(k))
        if k <= table_k:
            vel = collide(vel, wp.vec3(0.0), wp.vec3(0.0, 0.0, 1.0), table_mu)
        vel = node_colliders(vel, xi, dx, tau_s, bc, bR, bh, bv, bw, bmu, bface)
        idx = wp.vec3i(i, j, k)
        for a in range(3):
            if idx[a] < 2 and vel[a] < 0.0:
                vel[a] = 0.0
            if idx[a] > shape[a] - 3 and vel[a] > 0.0:
                vel[a] = 0.0
    grid_v[i, j, k] = vel
    grid_m[i, j, k] = 0.0
    grid_mv[i, j, k] = wp.vec3(0.0)


@wp.func
def g2p_particle(
    t: int,
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    C: wp.array(dtype=wp.mat33),
    F: wp.array(dtype=wp.mat33),
    tau: wp.array(dtype=wp.mat33),
    plastic: wp.array(dtype=float),
    model: wp.array(dtype=wp.int32),
    mu: wp.array(dtype=float),
    lam: wp.array(dtype=float),
    tau_y: wp.array(dtype=float),
    alpha: wp.array(dtype=float),
    grid_v: wp.array3d(dtype=wp.vec3),
    origin: wp.vec3,
    dx: float,
    dt: float,
    tau_s: float,
    table: int,
    table_mu: float,
    bc: wp.array(dtype=wp.vec3),
    bR: wp.array(dtype=wp.mat33),
    bh: wp.array(dtype=wp.vec3),
    bv: wp.array(dtype=wp.vec3),
    shape: wp.vec3i,
    max_speed: float,
    Uw: wp.array(dtype=wp.mat33),
    warm: int,
):
    """Gather, advect, update F (return mapping and next stress), push out of colliders; returns the particle's
    speed, or -1 when the update is non-finite or faster than ``max_speed`` (a divergence)."""
    p = x[t]
    inv_dx = 1.0 / dx
    base, fx = stencil_base(p, origin, inv_dx, shape)
    w = bspline_weights(fx)
    nv = wp.vec3(0.0)
    nC = wp.mat33(0.0)
    for i in range(3):
        for j in range(3):
            for k in range(3):
                weight = w[i, 0] * w[j, 1] * w[k, 2]
                dpos = (wp.vec3(float(i), float(j), float(k)) - fx) * dx
                gv = grid_v[base[0] + i, base[1] + j, base[2] + k]
                nv += weight * gv
                nC += (4.0 * inv_dx * inv_dx * weight) * wp.outer(gv, dpos)
    xn = p + dt * nv
    Ft = (wp.identity(n=3, dtype=float) + dt * nC) * F[t]
    Fe = Ft
    dg = float(0.0)  # noqa: UP018 (a Warp variable, assigned in a branch)
    taun = wp.mat33(0.0)
    Un = wp.mat33(0.0)
    if warm != 0:
        Fe, dg, taun, Un = elastic_response_warm(Ft, Uw[t], model[t], mu[t], lam[t], tau_y[t], alpha[t])
        Uw[t] = Un
    else:
        Fe, dg, taun, Un = elastic_response(Ft, model[t], mu[t], lam[t], tau_y[t], alpha[t])
    if table != 0 and xn[2] < 0.0:
        # Coulomb friction for the particles the plane stops: the tangential speed drops by mu * normal speed.
        vn = wp.max(-nv[2], 0.0) + (-xn[2]) / dt
        vt = wp.vec3(nv[0], nv[1], 0.0)
        tn = wp.length(vt)
        scale = wp.where(tn > 0.0, wp.max(0.0, 1.0 - table_mu * vn / wp.max(tn, 1.0e-20)), 0.0)
        nv = wp.vec3(nv[0] * scale, nv[1] * scale, wp.max(nv[2], 0.0))
        xn = wp.vec3(p[0] + dt * nv[0], p[1] + dt * nv[1], 0.0)
    for b in range(bc.shape[0]):
        xn = push_out(p, xn, bc[b] + bv[b] * tau_s, bc[b] + bv[b] * (tau_s + dt), bR[b], bh[b])
    speed = wp.length(nv)
    x[t] = xn
    v[t] = nv
    C[t] = nC
    F[t] = Fe
    plastic[t] = plastic[t] + dg
    tau[t] = taun
    if not (speed <= max_speed) or not (wp.isfinite(xn[0]) and wp.isfinite(xn[1]) and wp.isfinite(xn[2])):
        return -1.0
    return speed


@wp.func
def finite3(p: wp.vec3):
    return wp.isfinite(p[0]) and wp.isfinite(p[1]) and wp.isfinite(p[2])


@wp.kernel
def stress_kernel(
    F: wp.array(dtype=wp.mat33),
    model: wp.array(dtype=wp.int32),
    mu: wp.array(dtype=float),
    lam: wp.array(dtype=float),
    tau: wp.array(dtype=wp.mat33),
    Uw: wp.array(dtype=wp.mat33),
):
    t = wp.tid()
    tau[t] = kirchhoff_stress(F[t], model[t], mu[t], lam[t])
    U, s, V = wp.svd3(F[t])
    Uw[t] = U


# --- the parallel layout: one thread per particle or node, three launches a substep ----------------------------
@wp.kernel
def p2g_kernel(
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    C: wp.array(dtype=wp.mat33),
    tau: wp.array(dtype=wp.mat33),
    mass: wp.array(dtype=float),
    vol: wp.array(dtype=float),
    grid_m: wp.array3d(dtype=float),
    grid_mv: wp.array3d(dtype=wp.vec3),
    origin: wp.vec3,
    dx: float,
    dt: float,
    shape: wp.vec3i,
):
    t = wp.tid()
    p = x[t]
    if finite3(p):
        p2g_particle(p, v[t], C[t], tau[t], mass[t], vol[t], grid_m, grid_mv, origin, dx, dt, shape)


@wp.kernel
def grid_kernel(
    grid_m: wp.array3d(dtype=float),
    grid_mv: wp.array3d(dtype=wp.vec3),
    grid_v: wp.array3d(dtype=wp.vec3),
    origin: wp.vec3,
    dx: float,
    dt: float,
    tau_s: float,
    gravity: wp.vec3,
    damp: float,
    table_k: int,
    table_mu: float,
    bc: wp.array(dtype=wp.vec3),
    bR: wp.array(dtype=wp.mat33),
    bh: wp.array(dtype=wp.vec3),
    bv: wp.array(dtype=wp.vec3),
    bw: wp.array(dtype=wp.vec3),
    bmu: wp.array(dtype=float),
    bface: wp.array(dtype=wp.int32),
    shape: wp.vec3i,
):
    i, j, k = wp.tid()
    grid_node(
        i,
        j,
        k,
        grid_m,
        grid_mv,
        grid_v,
        origin,
        dx,
        dt,
        tau_s,
        gravity,
        damp,
        table_k,
        table_mu,
        bc,
        bR,
        bh,
        bv,
        bw,
        bmu,
        bface,
        shape,
    )


@wp.kernel
def g2p_kernel(
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    C: wp.array(dtype=wp.mat33),
    F: wp.array(dtype=wp.mat33),
    tau: wp.array(dtype=wp.mat33),
    plastic: wp.array(dtype=float),
    model: wp.array(dtype=wp.int32),
    mu: wp.array(dtype=float),
    lam: wp.array(dtype=float),
    tau_y: wp.array(dtype=float),
    alpha: wp.array(dtype=float),
    grid_v: wp.array3d(dtype=wp.vec3),
    origin: wp.vec3,
    dx: float,
    dt: float,
    tau_s: float,
    table: int,
    table_mu: float,
    bc: wp.array(dtype=wp.vec3),
    bR: wp.array(dtype=wp.mat33),
    bh: wp.array(dtype=wp.vec3),
    bv: wp.array(dtype=wp.vec3),
    shape: wp.vec3i,
    max_speed: float,
    bad: wp.array(dtype=wp.int32),
    vmax: wp.array(dtype=float),
    Uw: wp.array(dtype=wp.mat33),
    warm: int,
):
    t = wp.tid()
    if not finite3(x[t]):
        wp.atomic_add(bad, 0, 1)
        return
    speed = g2p_particle(
        t,
        x,
        v,
        C,
        F,
        tau,
        plastic,
        model,
        mu,
        lam,
        tau_y,
        alpha,
        grid_v,
        origin,
        dx,
        dt,
        tau_s,
        table,
        table_mu,
        bc,
        bR,
        bh,
        bv,
        shape,
        max_speed,
        Uw,
        warm,
    )
    if speed < 0.0:
        wp.atomic_add(bad, 0, 1)
    else:
        wp.atomic_max(vmax, 0, speed)


# --- the fused layout: a frame of substeps in one single-threaded launch, on the touched nodes only -------------
@wp.kernel
def fused_frame_kernel(
    n_sub: int,
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    C: wp.array(dtype=wp.mat33),
    F: wp.array(dtype=wp.mat33),
    tau: wp.array(dtype=wp.mat33),
    plastic: wp.array(dtype=float),
    mass: wp.array(dtype=float),
    vol: wp.array(dtype=float),
    model: wp.array(dtype=wp.int32),
    mu: wp.array(dtype=float),
    lam: wp.array(dtype=float),
    tau_y: wp.array(dtype=float),
    alpha: wp.array(dtype=float),
    grid_m: wp.array3d(dtype=float),
    grid_mv: wp.array3d(dtype=wp.vec3),
    grid_v: wp.array3d(dtype=wp.vec3),
    mark: wp.array3d(dtype=wp.int32),
    active: wp.array(dtype=wp.vec3i),
    origin: wp.vec3,
    dx: float,
    dt: float,
    gravity: wp.vec3,
    damp: float,
    table: int,
    table_k: int,
    table_mu: float,
    bc: wp.array(dtype=wp.vec3),
    bR: wp.array(dtype=wp.mat33),
    bh: wp.array(dtype=wp.vec3),
    bv: wp.array(dtype=wp.vec3),
    bw: wp.array(dtype=wp.vec3),
    bmu: wp.array(dtype=float),
    bface: wp.array(dtype=wp.int32),
    shape: wp.vec3i,
    max_speed: float,
    bad: wp.array(dtype=wp.int32),
    vmax: wp.array(dtype=float),
    Uw: wp.array(dtype=wp.mat33),
    warm: int,
):
    n = x.shape[0]
    inv_dx = 1.0 / dx
    n_bad = int(0)  # noqa: UP018 (a Warp literal is a constant; int() makes a variable the loop may change)
    top = float(0.0)  # noqa: UP018
    for s in range(n_sub):
        tau_s = float(s) * dt
        # P2G, listing each node a stencil touches once (G2P reads exactly these nodes: x has not moved yet).
        n_act = int(0)  # noqa: UP018
        for t in range(n):
            p = x[t]
            if finite3(p):
                base, fx = stencil_base(p, origin, inv_dx, shape)
                for i in range(3):
                    for j in range(3):
                        for k in range(3):
                            if mark[base[0] + i, base[1] + j, base[2] + k] == 0:
                                mark[base[0] + i, base[1] + j, base[2] + k] = 1
                                active[n_act] = wp.vec3i(base[0] + i, base[1] + j, base[2] + k)
                                n_act += 1
                p2g_particle(p, v[t], C[t], tau[t], mass[t], vol[t], grid_m, grid_mv, origin, dx, dt, shape)
        for a in range(n_act):
            node = active[a]
            grid_node(
                node[0],
                node[1],
                node[2],
                grid_m,
                grid_mv,
                grid_v,
                origin,
                dx,
                dt,
                tau_s,
                gravity,
                damp,
                table_k,
                table_mu,
                bc,
                bR,
                bh,
                bv,
                bw,
                bmu,
                bface,
                shape,
            )
            mark[node[0], node[1], node[2]] = 0
        for t in range(n):
            if not finite3(x[t]):
                n_bad += 1
            else:
                speed = g2p_particle(
                    t,
                    x,
                    v,
                    C,
                    F,
                    tau,
                    plastic,
                    model,
                    mu,
                    lam,
                    tau_y,
                    alpha,
                    grid_v,
                    origin,
                    dx,
                    dt,
                    tau_s,
                    table,
                    table_mu,
                    bc,
                    bR,
                    bh,
                    bv,
                    shape,
                    max_speed,
                    Uw,
                    warm,
                )
                if speed < 0.0:
                    n_bad += 1
                else:
                    top = wp.max(top, speed)
    bad[0] = bad[0] + n_bad
    vmax[0] = wp.max(vmax[0], top)


Layout = Literal["auto", "fused", "parallel"]


def resolve_device(device: str) -> str:
    """ "auto" -> "cuda" when Warp sees a GPU, else "cpu"; anything else is passed through."""
    wp.init()
    if device == "auto":
        return "cuda" if wp.get_cuda_device_count() > 0 else "cpu"
    if device.startswith("cuda") and wp.get_cuda_device_count() == 0:
        raise ConfigError(f"MPMConfig.device={device!r}, but Warp sees no CUDA device; use device='cpu' or 'auto'")
    return device


def resolve_layout(layout: Layout, device: str) -> str:
    """ "auto" -> "fused" on the CPU (one thread: launches and empty nodes cost most), "parallel" on a GPU."""
    if layout == "auto":
        return "fused" if wp.get_device(device).is_cpu else "parallel"
    return layout


class WarpMPM:
    """State arrays plus substeps on one grid, on a Warp device. Same interface as ``NumpyMPM``."""

    name = "warp"

    def __init__(
        self,
        problem: Problem,
        grid: Grid,
        device: str = "auto",
        max_speed_m_s: float = 20.0,
        layout: Layout = "auto",
        warm_eigen: bool = True,
    ):
        self.p, self.g = problem, grid
        self.warm = int(warm_eigen)
        self.device = resolve_device(device)
        self.layout = resolve_layout(layout, self.device)
        self.max_speed = float(max_speed_m_s)
        d = self.device
        n = len(problem.mass_kg)
        self.n = n
        f32 = np.float32
        self.mass = wp.array(problem.mass_kg.astype(f32), dtype=float, device=d)
        self.vol = wp.array(problem.vol_m3.astype(f32), dtype=float, device=d)
        self.model = wp.array(problem.model.astype(np.int32), dtype=wp.int32, device=d)
        self.mu = wp.array(problem.mu_pa.astype(f32), dtype=float, device=d)
        self.lam = wp.array(problem.lam_pa.astype(f32), dtype=float, device=d)
        self.tau_y = wp.array(problem.yield_pa.astype(f32), dtype=float, device=d)
        self.alpha = wp.array(problem.dp_alpha.astype(f32), dtype=float, device=d)
        self.x = wp.zeros(n, dtype=wp.vec3, device=d)
        self.v = wp.zeros(n, dtype=wp.vec3, device=d)
        self.C = wp.zeros(n, dtype=wp.mat33, device=d)
        self.F = wp.zeros(n, dtype=wp.mat33, device=d)
        self.tau = wp.zeros(n, dtype=wp.mat33, device=d)
        self.plastic = wp.zeros(n, dtype=float, device=d)
        self.Uw = wp.zeros(n, dtype=wp.mat33, device=d)  # b = F F^T's eigenvectors, the warm start of the next
        self.bad = wp.zeros(1, dtype=wp.int32, device=d)
        self.vmax = wp.zeros(1, dtype=float, device=d)
        self.grid_m = wp.zeros(grid.shape, dtype=float, device=d)
        self.grid_mv = wp.zeros(grid.shape, dtype=wp.vec3, device=d)
        self.grid_v = wp.zeros(grid.shape, dtype=wp.vec3, device=d)
        if self.layout == "fused":
            self.mark = wp.zeros(grid.shape, dtype=wp.int32, device=d)
            self.active = wp.zeros(int(np.prod(grid.shape)), dtype=wp.vec3i, device=d)
        self.origin = wp.vec3(*grid.origin_m.astype(f32))
        self.shape = wp.vec3i(*grid.shape)
        self.gravity = wp.vec3(*problem.gravity_m_s2.astype(f32))
        self.static = ToolFrame.static(problem.static_boxes)
        self._set_colliders(ToolFrame.empty())

    def _set_colliders(self, tools: ToolFrame) -> None:
        """Static boxes then the tool's, into arrays kept while the number of boxes stays (written in place)."""
        s, d = self.static, self.device
        fields = (
            (s.center_m, tools.center_m, wp.vec3, "bc"),
            (s.R_world_box, tools.R_world_box, wp.mat33, "bR"),
            (s.half_extents_m, tools.half_extents_m, wp.vec3, "bh"),
            (s.vel_m_s, tools.vel_m_s, wp.vec3, "bv"),
            (s.omega_rad_s, tools.omega_rad_s, wp.vec3, "bw"),
            (s.friction, tools.friction, float, "bmu"),
            (s.inner_face, tools.inner_face, wp.int32, "bface"),
        )
        k = len(s.friction) + len(tools.friction)
        fresh = getattr(self, "_n_boxes", None) != k
        self._n_boxes = k
        for a, b, dtype, name in fields:
            arr = np.concatenate([a, b]).astype(np.int32 if dtype is wp.int32 else np.float32)
            if k == 0:  # Warp arrays of length 0 are fine; keep the right trailing shape
                arr = arr.reshape((0,) + np.shape(a)[1:])
            if fresh:
                setattr(self, name, wp.array(arr, dtype=dtype, device=d))
            elif k:
                getattr(self, name).assign(arr)

    # --- state ------------------------------------------------------------------------------------------
    def set_state(self, x, v, C, F, plastic) -> None:
        f32 = np.float32
        self.x.assign(np.asarray(x, f32))
        self.v.assign(np.asarray(v, f32))
        self.C.assign(np.asarray(C, f32))
        self.F.assign(np.asarray(F, f32))
        self.plastic.assign(np.asarray(plastic, f32))
        self.bad.zero_()
        wp.launch(
            stress_kernel,
            dim=self.n,
            inputs=[self.F, self.model, self.mu, self.lam, self.tau, self.Uw],
            device=self.device,
        )

    def get_state(self) -> dict[str, np.ndarray]:
        return {
            "x": self.x.numpy().astype(float),
            "v": self.v.numpy().astype(float),
            "C": self.C.numpy().astype(float),
            "F": self.F.numpy().astype(float),
            "plastic": self.plastic.numpy().astype(float),
        }

    def positions(self) -> np.ndarray:
        return self.x.numpy().astype(float)

    def bad_count(self) -> int:
        return int(self.bad.numpy()[0])

    def max_speed_since(self, reset: bool = True) -> float:
        """The largest particle speed (m/s) of the substeps run since the last reset (synchronizes)."""
        out = float(self.vmax.numpy()[0])
        if reset:
            self.vmax.zero_()
        return out

    # --- substeps ---------------------------------------------------------------------------------------
    def run(self, n_substeps: int, dt: float, tools: ToolFrame) -> None:
        """``n_substeps`` substeps with the tool frame starting now; launches only, no synchronization."""
        self._set_colliders(tools)
        p, d = self.p, self.device
        dx = float(self.g.dx_m)
        damp = float(np.exp(-p.damping_per_s * dt))
        table = int(p.table)
        table_k = table_node_layer(self.g) if p.table else -1
        mu_t = float(p.table_friction)
        if self.layout == "fused":
            wp.launch(
                fused_frame_kernel,
                dim=1,
                inputs=[
                    int(n_substeps),
                    self.x,
                    self.v,
                    self.C,
                    self.F,
                    self.tau,
                    self.plastic,
                    self.mass,
                    self.vol,
                    self.model,
                    self.mu,
                    self.lam,
                    self.tau_y,
                    self.alpha,
                    self.grid_m,
                    self.grid_mv,
                    self.grid_v,
                    self.mark,
                    self.active,
                    self.origin,
                    dx,
                    float(dt),
                    self.gravity,
                    damp,
                    table,
                    table_k,
                    mu_t,
                    self.bc,
                    self.bR,
                    self.bh,
                    self.bv,
                    self.bw,
                    self.bmu,
                    self.bface,
                    self.shape,
                    self.max_speed,
                    self.bad,
                    self.vmax,
                    self.Uw,
                    self.warm,
                ],
                device=d,
            )
            return
        for k in range(n_substeps):
            tau_s = float(k * dt)
            self._p2g(dt)
            wp.launch(
                grid_kernel,
                dim=self.g.shape,
                inputs=[
                    self.grid_m,
                    self.grid_mv,
                    self.grid_v,
                    self.origin,
                    dx,
                    dt,
                    tau_s,
                    self.gravity,
                    damp,
                    table_k,
                    mu_t,
                    self.bc,
                    self.bR,
                    self.bh,
                    self.bv,
                    self.bw,
                    self.bmu,
                    self.bface,
                    self.shape,
                ],
                device=d,
            )
            wp.launch(
                g2p_kernel,
                dim=self.n,
                inputs=[
                    self.x,
                    self.v,
                    self.C,
                    self.F,
                    self.tau,
                    self.plastic,
                    self.model,
                    self.mu,
                    self.lam,
                    self.tau_y,
                    self.alpha,
                    self.grid_v,
                    self.origin,
                    dx,
                    dt,
                    tau_s,
                    table,
                    mu_t,
                    self.bc,
                    self.bR,
                    self.bh,
                    self.bv,
                    self.shape,
                    self.max_speed,
                    self.bad,
                    self.vmax,
                    self.Uw,
                    self.warm,
                ],
                device=d,
            )

    def _p2g(self, dt: float) -> None:
        wp.launch(
            p2g_kernel,
            dim=self.n,
            inputs=[
                self.x,
                self.v,
                self.C,
                self.tau,
                self.mass,
                self.vol,
                self.grid_m,
                self.grid_mv,
                self.origin,
                float(self.g.dx_m),
                float(dt),
                self.shape,
            ],
            device=self.device,
        )

    def grid_mass_after_p2g(self, dt: float) -> np.ndarray:
        """Grid node masses after one P2G from the current state (for the mass-conservation check)."""
        self._p2g(dt)
        m = self.grid_m.numpy().astype(float).ravel()
        self.grid_m.zero_()
        self.grid_mv.zero_()
        return m
