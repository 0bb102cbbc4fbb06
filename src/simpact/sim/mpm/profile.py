"""Where an MPM substep's time goes: the Warp solver's stages timed one by one (imports Warp).

``substep_profile`` runs substeps of a fused-layout ``WarpMPM`` with each of the frame kernel's three stages
launched on its own and timed: particle-to-grid (with the touched-node list), the grid update (the table,
colliders, walls) and grid-to-particle (gather, advection, constitutive update, push-out). The stages are the
solver's own device functions, so what is timed is the code a frame runs. Side-effect-free kernels over the
same state then time the parts inside the stages: the grid's collider loop, the particles' push-out, and the
constitutive update (one decomposition, the return mapping, the stress), of which an SVD alone. Launch
overhead is measured with an empty kernel and subtracted from each stage.
"""

from __future__ import annotations

import time

import numpy as np

from simpact.sim.mpm import warp_solver as ws
from simpact.sim.mpm.numpy_reference import ToolFrame
from simpact.sim.mpm.warp_types import Boxes, Nodes, Particles, Step

wp = ws.wp


@wp.kernel
def _empty_kernel(n: int):
    pass


@wp.kernel
def _p2g_stage(
    P: Particles,
    G: Nodes,
    dt: float,
    mark: wp.array3d(dtype=wp.int32),
    active: wp.array(dtype=wp.vec3i),
    n_active: wp.array(dtype=int),
):
    n_active[0] = ws.p2g_touched(P, G, dt, mark, active)


@wp.kernel
def _grid_stage(
    n_active: wp.array(dtype=int),
    active: wp.array(dtype=wp.vec3i),
    mark: wp.array3d(dtype=wp.int32),
    G: Nodes,
    S: Step,
    B: Boxes,
):
    ws.grid_touched(n_active[0], active, mark, G, S, 0.0, B)


@wp.kernel
def _g2p_stage(P: Particles, G: Nodes, S: Step, B: Boxes, bad: wp.array(dtype=wp.int32)):
    n_bad, top = ws.g2p_serial(P, G, S, 0.0, B)
    bad[0] = bad[0] + n_bad


@wp.kernel
def _grid_collisions(
    n_active: wp.array(dtype=int), active: wp.array(dtype=wp.vec3i), G: Nodes, B: Boxes, out: wp.array(dtype=wp.vec3)
):
    """The grid update's collider loop alone, on the touched nodes' velocities (writes only ``out``)."""
    for a in range(n_active[0]):
        node = active[a]
        xi = G.origin + G.dx * wp.vec3(float(node[0]), float(node[1]), float(node[2]))
        out[a] = ws.node_colliders(G.v[node[0], node[1], node[2]], xi, G.dx, 0.0, B)


@wp.kernel
def _push_out(P: Particles, S: Step, B: Boxes, out: wp.array(dtype=wp.vec3)):
    """G2P's particle push-out from the colliders alone (writes only ``out``)."""
    for t in range(P.x.shape[0]):
        out[t] = ws.push_out_boxes(P.x[t], P.x[t] + S.dt * P.v[t], B, 0.0, S.dt)


@wp.kernel
def _constitutive(P: Particles, S: Step, out: wp.array(dtype=wp.mat33)):
    """G2P's constitutive update alone: the decomposition, the return mapping and the stress (writes ``out``)."""
    for t in range(P.x.shape[0]):
        Ft = (wp.identity(n=3, dtype=float) + S.dt * P.C[t]) * P.F[t]
        Fe, dg, taun, Un = ws.elastic_update(Ft, P, t, S.warm)
        out[t] = Fe + taun * dg + Un


@wp.kernel
def _svd_only(P: Particles, dt: float, out: wp.array(dtype=wp.mat33)):
    for t in range(P.x.shape[0]):
        U, s, V = wp.svd3((wp.identity(n=3, dtype=float) + dt * P.C[t]) * P.F[t])
        out[t] = U * wp.diag(s) * V


def _timed(kernel, dim, inputs, device) -> float:
    t = time.perf_counter()
    wp.launch(kernel, dim=dim, inputs=inputs, device=device)
    wp.synchronize_device(device)
    return time.perf_counter() - t


def substep_profile(be: ws.WarpMPM, dt: float, tools: ToolFrame, n_substeps: int = 100) -> dict[str, float]:
    """Milliseconds per substep of each stage and part, over ``n_substeps`` substeps of ``be`` (advances its state).

    Keys: p2g, grid_update, g2p (the stages, summing to a substep), grid_collisions and push_out (the colliders'
    share of the grid update and of G2P), constitutive (one decomposition, the return mapping and the stress:
    part of G2P) and svd (for comparison), launch_overhead (per launch, already subtracted), active_nodes (the
    mean number of grid nodes touched), grid_nodes (the dense grid's).
    """
    if be.layout != "fused":
        raise ValueError("substep_profile times the fused layout's stages; build WarpMPM(layout='fused')")
    d, P, G, B = be.device, be.particles, be.nodes, be.boxes
    be._set_colliders(tools)
    S = be.step_constants(dt)
    n_active = wp.zeros(1, dtype=int, device=d)
    scratch_v = wp.zeros(int(np.prod(be.g.shape)), dtype=wp.vec3, device=d)
    scratch_x = wp.zeros(be.n, dtype=wp.vec3, device=d)
    scratch_F = wp.zeros(be.n, dtype=wp.mat33, device=d)
    sums = dict.fromkeys(("p2g", "grid_update", "g2p", "grid_collisions", "push_out", "constitutive", "svd"), 0.0)
    # The grid-side parts run between the grid update and G2P (on this substep's velocities and touched nodes).
    stages = (
        ("p2g", _p2g_stage, [P, G, S.dt, be.mark, be.active, n_active]),
        ("grid_update", _grid_stage, [n_active, be.active, be.mark, G, S, B]),
        ("grid_collisions", _grid_collisions, [n_active, be.active, G, B, scratch_v]),
        ("constitutive", _constitutive, [P, S, scratch_F]),
        ("svd", _svd_only, [P, S.dt, scratch_F]),
        ("push_out", _push_out, [P, S, B, scratch_x]),
        ("g2p", _g2p_stage, [P, G, S, B, be.bad]),
    )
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
