"""Where an MPM substep's time goes: the Warp solver's stages timed one by one (imports Warp).

``substep_profile`` runs substeps of a ``WarpMPM`` with each stage launched on its own and timed:
particle-to-grid (with the fused layout's touched-node list), the grid update (the table, colliders, walls),
grid-to-particle (gather, advection, constitutive update, push-out). Side-effect-free kernels over the same
state then time the parts inside the stages: the grid's tool and container collisions, the particles'
push-out, and the constitutive update (one SVD, the return mapping, the stress), of which the SVD alone.
Launch overhead is measured with an empty kernel and subtracted from each stage. The stages run serially
on one thread as in the fused layout, so the sum matches a fused substep to within the overhead.
"""

from __future__ import annotations

import time

import numpy as np

from simpact.sim.mpm import warp_solver as ws
from simpact.sim.mpm.numpy_reference import ToolFrame
from simpact.sim.mpm.problem import table_node_layer

wp = ws.wp


@wp.kernel
def _empty_kernel(n: int):
    pass


@wp.kernel
def _p2g_stage(
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    C: wp.array(dtype=wp.mat33),
    tau: wp.array(dtype=wp.mat33),
    mass: wp.array(dtype=float),
    vol: wp.array(dtype=float),
    grid_m: wp.array3d(dtype=float),
    grid_mv: wp.array3d(dtype=wp.vec3),
    mark: wp.array3d(dtype=wp.int32),
    active: wp.array(dtype=wp.vec3i),
    n_active: wp.array(dtype=int),
    origin: wp.vec3,
    dx: float,
    dt: float,
    shape: wp.vec3i,
):
    n_act = int(0)  # noqa: UP018
    for t in range(x.shape[0]):
        p = x[t]
        if ws.finite3(p):
            base, fx = ws.stencil_base(p, origin, 1.0 / dx, shape)
            for i in range(3):
                for j in range(3):
                    for k in range(3):
                        if mark[base[0] + i, base[1] + j, base[2] + k] == 0:
                            mark[base[0] + i, base[1] + j, base[2] + k] = 1
                            active[n_act] = wp.vec3i(base[0] + i, base[1] + j, base[2] + k)
                            n_act += 1
            ws.p2g_particle(p, v[t], C[t], tau[t], mass[t], vol[t], grid_m, grid_mv, origin, dx, dt, shape)
    n_active[0] = n_act


@wp.kernel
def _grid_stage(
    n_active: wp.array(dtype=int),
    active: wp.array(dtype=wp.vec3i),
    mark: wp.array3d(dtype=wp.int32),
    grid_m: wp.array3d(dtype=float),
    grid_mv: wp.array3d(dtype=wp.vec3),
    grid_v: wp.array3d(dtype=wp.vec3),
    origin: wp.vec3,
    dx: float,
    dt: float,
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
    for a in range(n_active[0]):
        node = active[a]
        ws.grid_node(
            node[0],
            node[1],
            node[2],
            grid_m,
            grid_mv,
            grid_v,
            origin,
            dx,
            dt,
            0.0,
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


@wp.kernel
def _g2p_stage(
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
    table: int,
    table_mu: float,
    bc: wp.array(dtype=wp.vec3),
    bR: wp.array(dtype=wp.mat33),
    bh: wp.array(dtype=wp.vec3),
    bv: wp.array(dtype=wp.vec3),
    shape: wp.vec3i,
    max_speed: float,
    bad: wp.array(dtype=wp.int32),
    Uw: wp.array(dtype=wp.mat33),
    warm: int,
):
    for t in range(x.shape[0]):
        if ws.finite3(x[t]):
            s = ws.g2p_particle(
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
                0.0,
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
            if s < 0.0:
                bad[0] = bad[0] + 1


@wp.kernel
def _grid_collisions(
    n_active: wp.array(dtype=int),
    active: wp.array(dtype=wp.vec3i),
    grid_v: wp.array3d(dtype=wp.vec3),
    origin: wp.vec3,
    dx: float,
    bc: wp.array(dtype=wp.vec3),
    bR: wp.array(dtype=wp.mat33),
    bh: wp.array(dtype=wp.vec3),
    bv: wp.array(dtype=wp.vec3),
    bw: wp.array(dtype=wp.vec3),
    bmu: wp.array(dtype=float),
    bface: wp.array(dtype=wp.int32),
    out: wp.array(dtype=wp.vec3),
):
    """The grid update's collider loop alone, on the touched nodes' velocities (writes only ``out``)."""
    for a in range(n_active[0]):
        node = active[a]
        xi = origin + dx * wp.vec3(float(node[0]), float(node[1]), float(node[2]))
        out[a] = ws.node_colliders(grid_v[node[0], node[1], node[2]], xi, dx, 0.0, bc, bR, bh, bv, bw, bmu, bface)


@wp.kernel
def _push_out(
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    dt: float,
    bc: wp.array(dtype=wp.vec3),
    bR: wp.array(dtype=wp.mat33),
    bh: wp.array(dtype=wp.vec3),
    bv: wp.array(dtype=wp.vec3),
    out: wp.array(dtype=wp.vec3),
):
    """G2P's particle push-out from the colliders alone (writes only ``out``)."""
    for t in range(x.shape[0]):
        p = x[t]
        xn = p + dt * v[t]
        for b in range(bc.shape[0]):
            xn = ws.push_out(p, xn, bc[b], bc[b] + bv[b] * dt, bR[b], bh[b])
        out[t] = xn


@wp.kernel
def _constitutive(
    F: wp.array(dtype=wp.mat33),
    C: wp.array(dtype=wp.mat33),
    dt: float,
    model: wp.array(dtype=wp.int32),
    mu: wp.array(dtype=float),
    lam: wp.array(dtype=float),
    tau_y: wp.array(dtype=float),
    alpha: wp.array(dtype=float),
    out: wp.array(dtype=wp.mat33),
    Uw: wp.array(dtype=wp.mat33),
    warm: int,
):
    """G2P's constitutive update alone: the decomposition, the return mapping and the stress (writes ``out``)."""
    for t in range(F.shape[0]):
        Ft = (wp.identity(n=3, dtype=float) + dt * C[t]) * F[t]
        Fe = Ft
        dg = float(0.0)  # noqa: UP018 (a Warp variable, assigned in a branch)
        taun = wp.mat33(0.0)
        Un = wp.mat33(0.0)
        if warm != 0:
            Fe, dg, taun, Un = ws.elastic_response_warm(Ft, Uw[t], model[t], mu[t], lam[t], tau_y[t], alpha[t])
        else:
            Fe, dg, taun, Un = ws.elastic_response(Ft, model[t], mu[t], lam[t], tau_y[t], alpha[t])
        out[t] = Fe + taun * dg + Un


@wp.kernel
def _svd_only(F: wp.array(dtype=wp.mat33), C: wp.array(dtype=wp.mat33), dt: float, out: wp.array(dtype=wp.mat33)):
    for t in range(F.shape[0]):
        U, s, V = wp.svd3((wp.identity(n=3, dtype=float) + dt * C[t]) * F[t])
        out[t] = U * wp.diag(s) * V


def _timed(kernel, dim, inputs, device) -> float:
    t = time.perf_counter()
    wp.launch(kernel, dim=dim, inputs=inputs, device=device)
    wp.synchronize_device(device)
    return time.perf_counter() - t


def substep_profile(be: ws.WarpMPM, dt: float, tools: ToolFrame, n_substeps: int = 100) -> dict[str, float]:
    """Milliseconds per substep of each stage and part, over ``n_substeps`` substeps of ``be`` (advances its state).

    Keys: p2g, grid_update, g2p (the stages, summing to a substep), grid_collisions and push_out (the colliders'
    share of the grid update and of G2P), constitutive (one SVD, the return mapping and the stress: part of
    G2P) and svd (part of constitutive), launch_overhead (per launch, already subtracted), active_nodes (the
    mean number of grid nodes touched), grid_nodes (the dense grid's).
    """
    if be.layout != "fused":
        raise ValueError("substep_profile times the fused layout's stages; build WarpMPM(layout='fused')")
    d, p = be.device, be.p
    be._set_colliders(tools)
    dx = float(be.g.dx_m)
    damp = float(np.exp(-p.damping_per_s * dt))
    table_k = table_node_layer(be.g) if p.table else -1
    mu_t = float(p.table_friction)
    n_active = wp.zeros(1, dtype=int, device=d)
    scratch_v = wp.zeros(int(np.prod(be.g.shape)), dtype=wp.vec3, device=d)
    scratch_x = wp.zeros(be.n, dtype=wp.vec3, device=d)
    scratch_F = wp.zeros(be.n, dtype=wp.mat33, device=d)
    sums = dict.fromkeys(("p2g", "grid_update", "g2p", "grid_collisions", "push_out", "constitutive", "svd"), 0.0)
    stages = (
        (
            "p2g",
            _p2g_stage,
            [
                be.x,
                be.v,
                be.C,
                be.tau,
                be.mass,
                be.vol,
                be.grid_m,
                be.grid_mv,
                be.mark,
                be.active,
                n_active,
                be.origin,
                dx,
                dt,
                be.shape,
            ],
        ),
        (
            "grid_update",
            _grid_stage,
            [
                n_active,
                be.active,
                be.mark,
                be.grid_m,
                be.grid_mv,
                be.grid_v,
                be.origin,
                dx,
                dt,
                be.gravity,
                damp,
                table_k,
                mu_t,
                be.bc,
                be.bR,
                be.bh,
                be.bv,
                be.bw,
                be.bmu,
                be.bface,
                be.shape,
            ],
        ),
        (
            "grid_collisions",
            _grid_collisions,
            [
                n_active,
                be.active,
                be.grid_v,
                be.origin,
                dx,
                be.bc,
                be.bR,
                be.bh,
                be.bv,
                be.bw,
                be.bmu,
                be.bface,
                scratch_v,
            ],
        ),
        (
            "constitutive",
            _constitutive,
            [be.F, be.C, dt, be.model, be.mu, be.lam, be.tau_y, be.alpha, scratch_F, be.Uw, be.warm],
        ),
        ("svd", _svd_only, [be.F, be.C, dt, scratch_F]),
        ("push_out", _push_out, [be.x, be.v, dt, be.bc, be.bR, be.bh, be.bv, scratch_x]),
        (
            "g2p",
            _g2p_stage,
            [
                be.x,
                be.v,
                be.C,
                be.F,
                be.tau,
                be.plastic,
                be.model,
                be.mu,
                be.lam,
                be.tau_y,
                be.alpha,
                be.grid_v,
                be.origin,
                dx,
                dt,
                int(p.table),
                mu_t,
                be.bc,
                be.bR,
                be.bh,
                be.bv,
                be.shape,
                be.max_speed,
                be.bad,
                be.Uw,
                be.warm,
            ],
        ),
    )
    # The grid-side parts run between the grid update and G2P (on this substep's velocities and touched nodes).
    for _name, kernel, inputs in stages:  # compile / load the module, warm caches
        wp.launch(kernel, dim=1, inputs=inputs, device=d)
    overhead = min(_timed(_empty_kernel, 1, [0], d) for _ in range(50))
    nodes = 0
    for _ in range(n_substeps):
        for name, kernel, inputs in stages:
            sums[name] += _timed(kernel, 1, inputs, d)
            if name == "grid_update":
                nodes += int(n_active.numpy()[0])
    out = {k: max(0.0, v / n_substeps - overhead) * 1e3 for k, v in sums.items()}
    out["launch_overhead"] = overhead * 1e3
    out["active_nodes"] = nodes / n_substeps
    out["grid_nodes"] = float(np.prod(be.g.shape))
    return out
