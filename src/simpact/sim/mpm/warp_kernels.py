"""The Warp MPM kernels in two launch layouts over the same per-particle and per-node functions.

"parallel" launches the three stages as one thread per particle or grid node, every substep (the CUDA layout);
"fused" runs a whole frame of substeps in one single-threaded launch and updates only the grid nodes some
particle's stencil touches (the CPU layout: Warp runs CPU kernels on one thread, so three launches a substep
cost more in Python than the kernels, and most nodes of the dense grid are empty). Both give the same result up
to float32 summation order. The fused layout's three serial stages are device functions of their own, so that
the substep profile (``simpact.sim.mpm.profile``) times exactly the code a frame runs.
"""

from __future__ import annotations

from simpact.sim.mpm.warp_material import kirchhoff_stress
from simpact.sim.mpm.warp_transfer import finite3, g2p_particle, grid_node, p2g_particle, stencil_base
from simpact.sim.mpm.warp_types import Boxes, Nodes, Particles, Step, wp


@wp.kernel
def stress_kernel(P: Particles):
    """The Kirchhoff stress of the current F and its left singular vectors (the first warm start)."""
    t = wp.tid()
    P.tau[t] = kirchhoff_stress(P.F[t], P.model[t], P.mu[t], P.lam[t])
    U, s, V = wp.svd3(P.F[t])
    P.Uw[t] = U


# --- the parallel layout: one thread per particle or node, three launches a substep ----------------------------
@wp.kernel
def p2g_kernel(P: Particles, G: Nodes, dt: float):
    t = wp.tid()
    if finite3(P.x[t]):
        p2g_particle(P, t, G, dt)


@wp.kernel
def grid_kernel(G: Nodes, S: Step, tau_s: float, B: Boxes):
    i, j, k = wp.tid()
    grid_node(i, j, k, G, S, tau_s, B)


@wp.kernel
def g2p_kernel(
    P: Particles, G: Nodes, S: Step, tau_s: float, B: Boxes, bad: wp.array(dtype=wp.int32), vmax: wp.array(dtype=float)
):
    t = wp.tid()
    if not finite3(P.x[t]):
        wp.atomic_add(bad, 0, 1)
        return
    speed = g2p_particle(t, P, G, S, tau_s, B)
    if speed < 0.0:
        wp.atomic_add(bad, 0, 1)
    else:
        wp.atomic_max(vmax, 0, speed)


# --- the fused layout: a frame of substeps in one single-threaded launch, on the touched nodes only -------------
@wp.func
def p2g_touched(P: Particles, G: Nodes, dt: float, mark: wp.array3d(dtype=wp.int32), active: wp.array(dtype=wp.vec3i)):
    """P2G of every finite particle, listing each node a stencil touches once in ``active``; returns how many.
    G2P reads exactly these nodes, since no particle has moved in between."""
    n_act = int(0)  # noqa: UP018 (a Warp literal is a constant; int() makes a variable the loop may change)
    inv_dx = 1.0 / G.dx
    for t in range(P.x.shape[0]):
        p = P.x[t]
        if finite3(p):
            base, fx = stencil_base(p, G.origin, inv_dx, G.shape)
            for i in range(3):
                for j in range(3):
                    for k in range(3):
                        if mark[base[0] + i, base[1] + j, base[2] + k] == 0:
                            mark[base[0] + i, base[1] + j, base[2] + k] = 1
                            active[n_act] = wp.vec3i(base[0] + i, base[1] + j, base[2] + k)
                            n_act += 1
            p2g_particle(P, t, G, dt)
    return n_act


@wp.func
def grid_touched(
    n_act: int,
    active: wp.array(dtype=wp.vec3i),
    mark: wp.array3d(dtype=wp.int32),
    G: Nodes,
    S: Step,
    tau_s: float,
    B: Boxes,
):
    """The grid update of the ``n_act`` touched nodes, clearing their marks for the next substep."""
    for a in range(n_act):
        node = active[a]
        grid_node(node[0], node[1], node[2], G, S, tau_s, B)
        mark[node[0], node[1], node[2]] = 0


@wp.func
def g2p_serial(P: Particles, G: Nodes, S: Step, tau_s: float, B: Boxes):
    """G2P of every particle in turn: (how many diverged or were non-finite, the largest speed of the others)."""
    n_bad = int(0)  # noqa: UP018
    top = float(0.0)  # noqa: UP018
    for t in range(P.x.shape[0]):
        if not finite3(P.x[t]):
            n_bad += 1
        else:
            speed = g2p_particle(t, P, G, S, tau_s, B)
            if speed < 0.0:
                n_bad += 1
            else:
                top = wp.max(top, speed)
    return n_bad, top


@wp.kernel
def fused_frame_kernel(
    n_sub: int,
    P: Particles,
    G: Nodes,
    S: Step,
    B: Boxes,
    mark: wp.array3d(dtype=wp.int32),
    active: wp.array(dtype=wp.vec3i),
    bad: wp.array(dtype=wp.int32),
    vmax: wp.array(dtype=float),
):
    n_bad = int(0)  # noqa: UP018
    top = float(0.0)  # noqa: UP018
    for s in range(n_sub):
        tau_s = float(s) * S.dt
        n_act = p2g_touched(P, G, S.dt, mark, active)
        grid_touched(n_act, active, mark, G, S, tau_s, B)
        nb, tp = g2p_serial(P, G, S, tau_s, B)
        n_bad += nb
        top = wp.max(top, tp)
    bad[0] = bad[0] + n_bad
    vmax[0] = wp.max(vmax[0], top)
