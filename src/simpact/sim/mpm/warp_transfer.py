"""The MLS-MPM transfers of one particle or one node on a Warp device: P2G, the grid update, G2P.

Both launch layouts (``warp_kernels``) are built from these functions, so they run the same arithmetic and
differ only in how the work is spread over threads. Per substep: P2G scatters mass and MLS momentum (with the
stress stored by the previous G2P); the grid update divides, adds gravity, applies the table, the boxes with
Coulomb friction and the grid's walls, and zeroes the scatter buffers for the next substep; G2P gathers
velocity and the affine matrix, advects, updates F with the return mapping, computes the next stress and
pushes particles out of the boxes. The scheme matches ``numpy_reference`` line for line (docs/mpm.md).
"""

from __future__ import annotations

from simpact.sim.mpm.warp_colliders import collide, node_colliders, push_out_boxes
from simpact.sim.mpm.warp_material import elastic_update
from simpact.sim.mpm.warp_types import Boxes, Nodes, Particles, Step, wp


@wp.func
def finite3(p: wp.vec3):
    return wp.isfinite(p[0]) and wp.isfinite(p[1]) and wp.isfinite(p[2])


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
def p2g_particle(P: Particles, t: int, G: Nodes, dt: float):
    """Scatter particle ``t``'s mass and MLS momentum (stress impulse included) to its 27 nodes."""
    p = P.x[t]
    m = P.mass[t]
    inv_dx = 1.0 / G.dx
    base, fx = stencil_base(p, G.origin, inv_dx, G.shape)
    w = bspline_weights(fx)
    affine = P.tau[t] * (-dt * P.vol[t] * 4.0 * inv_dx * inv_dx) + m * P.C[t]
    mv = m * P.v[t]
    for i in range(3):
        for j in range(3):
            for k in range(3):
                weight = w[i, 0] * w[j, 1] * w[k, 2]
                dpos = (wp.vec3(float(i), float(j), float(k)) - fx) * G.dx
                wp.atomic_add(G.mv, base[0] + i, base[1] + j, base[2] + k, weight * (mv + affine * dpos))
                wp.atomic_add(G.m, base[0] + i, base[1] + j, base[2] + k, weight * m)


@wp.func
def grid_node(i: int, j: int, k: int, G: Nodes, S: Step, tau_s: float, B: Boxes):
    """One node: momentum to velocity, gravity, damping, the table and the colliders, the grid's walls; then
    the node's scatter buffers are zeroed for the next substep."""
    m = G.m[i, j, k]
    vel = wp.vec3(0.0)
    if m > 0.0:
        vel = (G.mv[i, j, k] / m + S.dt * S.gravity) * S.damp
        xi = G.origin + G.dx * wp.vec3(float(i), float(j), float(k))
        if k <= S.table_k:
            vel = collide(vel, wp.vec3(0.0), wp.vec3(0.0, 0.0, 1.0), S.table_mu)
        vel = node_colliders(vel, xi, G.dx, tau_s, B)
        idx = wp.vec3i(i, j, k)
        for a in range(3):
            if idx[a] < 2 and vel[a] < 0.0:
                vel[a] = 0.0
            if idx[a] > G.shape[a] - 3 and vel[a] > 0.0:
                vel[a] = 0.0
    G.v[i, j, k] = vel
    G.m[i, j, k] = 0.0
    G.mv[i, j, k] = wp.vec3(0.0)


@wp.func
def g2p_particle(t: int, P: Particles, G: Nodes, S: Step, tau_s: float, B: Boxes):
    """Gather, advect, update F (return mapping and next stress), push out of colliders; returns the particle's
    speed, or -1 when the update is non-finite or faster than ``S.max_speed`` (a divergence)."""
    p = P.x[t]
    dt = S.dt
    inv_dx = 1.0 / G.dx
    base, fx = stencil_base(p, G.origin, inv_dx, G.shape)
    w = bspline_weights(fx)
    nv = wp.vec3(0.0)
    nC = wp.mat33(0.0)
    for i in range(3):
        for j in range(3):
            for k in range(3):
                weight = w[i, 0] * w[j, 1] * w[k, 2]
                dpos = (wp.vec3(float(i), float(j), float(k)) - fx) * G.dx
                gv = G.v[base[0] + i, base[1] + j, base[2] + k]
                nv += weight * gv
                nC += (4.0 * inv_dx * inv_dx * weight) * wp.outer(gv, dpos)
    xn = p + dt * nv
    Fe, dg, taun, Un = elastic_update((wp.identity(n=3, dtype=float) + dt * nC) * P.F[t], P, t, S.warm)
    if S.warm != 0:
        P.Uw[t] = Un
    if S.table != 0 and xn[2] < 0.0:
        # Coulomb friction for the particles the plane stops: the tangential speed drops by mu * normal speed.
        vn = wp.max(-nv[2], 0.0) + (-xn[2]) / dt
        vt = wp.vec3(nv[0], nv[1], 0.0)
        tn = wp.length(vt)
        scale = wp.where(tn > 0.0, wp.max(0.0, 1.0 - S.table_mu * vn / wp.max(tn, 1.0e-20)), 0.0)
        nv = wp.vec3(nv[0] * scale, nv[1] * scale, wp.max(nv[2], 0.0))
        xn = wp.vec3(p[0] + dt * nv[0], p[1] + dt * nv[1], 0.0)
    xn = push_out_boxes(p, xn, B, tau_s, dt)
    speed = wp.length(nv)
    P.x[t] = xn
    P.v[t] = nv
    P.C[t] = nC
    P.F[t] = Fe
    P.plastic[t] = P.plastic[t] + dg
    P.tau[t] = taun
    if not (speed <= S.max_speed) or not finite3(xn):
        return -1.0
    return speed
