"""Contact with the table and the box colliders on a Warp device: signed distance, Coulomb friction, push-out.

The grid update gives each node near a box the box's velocity in the normal direction with Coulomb friction
in the tangent plane (``node_colliders``); G2P then moves a particle that still ended inside a box back out
through the face it entered by (``push_out_boxes``), because a thin jaw moving a cell a substep would
otherwise let particles tunnel through it. The scheme matches ``numpy_reference`` (docs/mpm.md).
"""

from __future__ import annotations

from simpact.sim.mpm.warp_types import Boxes, wp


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
def node_colliders(vel: wp.vec3, xi: wp.vec3, dx: float, tau_s: float, B: Boxes):
    """A node's velocity after every box within a quarter cell of it (Coulomb friction, the box's motion)."""
    for b in range(B.c.shape[0]):
        c = B.c[b] + B.v[b] * tau_s
        # Thin plates are at least one cell thick for the grid, so every crossing meets a node.
        hg = wp.vec3(wp.max(B.h[b][0], 0.5 * dx), wp.max(B.h[b][1], 0.5 * dx), wp.max(B.h[b][2], 0.5 * dx))
        # A node farther from the centre than the half extents' sum plus a quarter cell is out of reach.
        reach = hg[0] + hg[1] + hg[2] + 0.25 * dx
        rel = xi - c
        if wp.dot(rel, rel) <= reach * reach:
            d, n = box_sdf(xi, c, B.R[b], hg)
            face = B.face[b]
            if face >= 0 and d < 0.0:
                sgn = wp.where(face % 2 == 1, 1.0, -1.0)
                n = sgn * wp.vec3(B.R[b][0, face / 2], B.R[b][1, face / 2], B.R[b][2, face / 2])
            if d < 0.25 * dx:
                vb = B.v[b] + wp.cross(B.w[b], rel)
                vel = collide(vel, vb, n, B.mu[b])
    return vel


@wp.func
def push_out_boxes(p: wp.vec3, xn: wp.vec3, B: Boxes, tau_s: float, dt: float):
    """``xn``, a particle's end-of-substep position from ``p``, pushed out of every box that moved over it."""
    for b in range(B.c.shape[0]):
        xn = push_out(p, xn, B.c[b] + B.v[b] * tau_s, B.c[b] + B.v[b] * (tau_s + dt), B.R[b], B.h[b])
    return xn
