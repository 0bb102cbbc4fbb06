"""The dough squeeze as a Taichi MLS-MPM, for the side-by-side benchmark in ``deformables_mpm.py``.

Written for this comparison (not Taichi's example code): the same discrete problem as simpact's Warp solver,
on Taichi's CPU backend (multi-threaded) with a dense grid, as the field's reference implementations lay it
out. The same particles, masses and volumes, the same grid (origin, spacing, shape), quadratic B-splines
with MLS/APIC transfer, Hencky strain with von Mises return mapping, the same time step, the table as a
frictional node layer and a particle clamp, and the paddle's moving boxes with Coulomb friction on the grid
and push-out of particles, frame by frame with the colliders simpact used. One kernel launch per substep
(its three loops run in parallel each).

Needs ``pip install 'simpact[taichi]'`` (taichi 1.7.4; Taichi reads its kernels' source, so this is a file).
"""

# No `from __future__ import annotations`: Taichi reads its kernels' annotations as objects.

import time

import numpy as np

MAX_BOXES = 16


def run_taichi_squeeze(problem, grid, frames, threads: int = 2) -> dict:
    """Replay ``frames`` [(n_substeps, dt, ToolFrame)] of simpact's dough squeeze in Taichi; returns the final
    positions (N, 3), the substeps and the seconds they took (after a warm-up compile)."""
    import taichi as ti

    from simpact.sim.mpm.problem import VON_MISES, table_node_layer

    if not np.all(problem.model == VON_MISES):
        raise ValueError("the Taichi squeeze implements the von Mises (plasticine) model only")
    ti.init(arch=ti.cpu, cpu_max_num_threads=threads, default_fp=ti.f32, log_level=ti.WARN)
    n = len(problem.mass_kg)
    shape = tuple(int(s) for s in grid.shape)
    dx = float(grid.dx_m)
    inv_dx = 1.0 / dx
    origin = ti.Vector([float(v) for v in grid.origin_m])
    mass = float(problem.mass_kg[0])
    vol = float(problem.vol_m3[0])
    mu = float(problem.mu_pa[0])
    lam = float(problem.lam_pa[0])
    tau_y = float(problem.yield_pa[0])
    gravity = ti.Vector([float(v) for v in problem.gravity_m_s2])
    table_k = table_node_layer(grid) if problem.table else -1
    table_mu = float(problem.table_friction)
    dt0 = float(frames[0][1])
    damp = float(np.exp(-problem.damping_per_s * dt0))
    sigma_min = 1e-4

    x = ti.Vector.field(3, ti.f32, n)
    v = ti.Vector.field(3, ti.f32, n)
    C = ti.Matrix.field(3, 3, ti.f32, n)
    F = ti.Matrix.field(3, 3, ti.f32, n)
    tau = ti.Matrix.field(3, 3, ti.f32, n)
    grid_m = ti.field(ti.f32, shape)
    grid_v = ti.Vector.field(3, ti.f32, shape)
    nb = ti.field(ti.i32, ())
    bc = ti.Vector.field(3, ti.f32, MAX_BOXES)
    bR = ti.Matrix.field(3, 3, ti.f32, MAX_BOXES)
    bh = ti.Vector.field(3, ti.f32, MAX_BOXES)
    bv = ti.Vector.field(3, ti.f32, MAX_BOXES)
    bw = ti.Vector.field(3, ti.f32, MAX_BOXES)
    bmu = ti.field(ti.f32, MAX_BOXES)
    bface = ti.field(ti.i32, MAX_BOXES)

    @ti.func
    def box_sdf(p, c, R, h):
        local = R.transpose() @ (p - c)
        q = ti.abs(local) - h
        qp = ti.max(q, 0.0)
        outside = qp.norm()
        qmax = ti.max(q[0], q[1], q[2])
        d = outside + ti.min(qmax, 0.0)
        sgn = ti.Vector([1.0 if local[i] >= 0.0 else -1.0 for i in ti.static(range(3))])
        nrm = qp * sgn
        if outside <= 0.0:
            nrm = ti.Vector([0.0, 0.0, 0.0])
            if q[0] >= q[1] and q[0] >= q[2]:
                nrm[0] = sgn[0]
            elif q[1] >= q[2]:
                nrm[1] = sgn[1]
            else:
                nrm[2] = sgn[2]
        return d, R @ nrm.normalized()

    @ti.func
    def collide(vel, vb, nrm, fric):
        out = vel
        vr = vel - vb
        vn = vr.dot(nrm)
        if vn < 0.0:
            vt = vr - vn * nrm
            tn = vt.norm()
            if tn + fric * vn <= 0.0:
                out = vb
            else:
                out = vb + vt * (1.0 + fric * vn / tn)
        return out

    @ti.func
    def push_out(p_old, p, c_old, c, R, h):
        out = p
        local = R.transpose() @ (p - c)
        q = ti.abs(local) - h
        if ti.max(q[0], q[1], q[2]) < 0.0:
            lo = R.transpose() @ (p_old - c_old)
            qo = ti.abs(lo) - h
            ref, qq = local, q
            if ti.max(qo[0], qo[1], qo[2]) >= 0.0:
                ref, qq = lo, qo
            a = 2
            if qq[0] >= qq[1] and qq[0] >= qq[2]:
                a = 0
            elif qq[1] >= qq[2]:
                a = 1
            local[a] = h[a] if ref[a] >= 0.0 else -h[a]
            out = c + R @ local
        return out

    @ti.func
    def stencil(p):
        X = (p - origin) * inv_dx
        for a in ti.static(range(3)):
            X[a] = ti.min(ti.max(X[a], 0.5 + 1e-4), shape[a] - 1.5 - 1e-4)
        base = ti.cast(ti.floor(X - 0.5), ti.i32)
        fx = X - ti.cast(base, ti.f32)
        w = [0.5 * (1.5 - fx) ** 2, 0.75 - (fx - 1.0) ** 2, 0.5 * (fx - 0.5) ** 2]
        return base, fx, w

    @ti.kernel
    def substep(dt: ti.f32, tau_s: ti.f32):
        for node in ti.grouped(grid_m):
            grid_m[node] = 0.0
            grid_v[node] = ti.Vector([0.0, 0.0, 0.0])
        for p in x:
            base, fx, w = stencil(x[p])
            affine = tau[p] * (-dt * vol * 4.0 * inv_dx * inv_dx) + mass * C[p]
            mv = mass * v[p]
            for i, j, k in ti.static(ti.ndrange(3, 3, 3)):
                off = ti.Vector([i, j, k])
                weight = w[i][0] * w[j][1] * w[k][2]
                dpos = (ti.cast(off, ti.f32) - fx) * dx
                grid_v[base + off] += weight * (mv + affine @ dpos)
                grid_m[base + off] += weight * mass
        for node in ti.grouped(grid_m):
            m = grid_m[node]
            if m > 0.0:
                vel = (grid_v[node] / m + dt * gravity) * damp
                xi = origin + dx * ti.cast(node, ti.f32)
                if node[2] <= table_k:
                    vel = collide(vel, ti.Vector([0.0, 0.0, 0.0]), ti.Vector([0.0, 0.0, 1.0]), table_mu)
                for b in range(nb[None]):
                    c = bc[b] + bv[b] * tau_s
                    hg = ti.max(bh[b], 0.5 * dx)
                    d, nrm = box_sdf(xi, c, bR[b], hg)
                    face = bface[b]
                    if face >= 0 and d < 0.0:
                        col = bR[b] @ ti.Vector([1.0 if face // 2 == a else 0.0 for a in ti.static(range(3))])
                        nrm = col * (1.0 if face % 2 == 1 else -1.0)
                    if d < 0.25 * dx:
                        vel = collide(vel, bv[b] + bw[b].cross(xi - c), nrm, bmu[b])
                for a in ti.static(range(3)):
                    if node[a] < 2 and vel[a] < 0.0:
                        vel[a] = 0.0
                    if node[a] > shape[a] - 3 and vel[a] > 0.0:
                        vel[a] = 0.0
                grid_v[node] = vel
        for p in x:
            pp = x[p]
            base, fx, w = stencil(pp)
            nv = ti.Vector([0.0, 0.0, 0.0])
            nC = ti.Matrix.zero(ti.f32, 3, 3)
            for i, j, k in ti.static(ti.ndrange(3, 3, 3)):
                off = ti.Vector([i, j, k])
                weight = w[i][0] * w[j][1] * w[k][2]
                dpos = (ti.cast(off, ti.f32) - fx) * dx
                gv = grid_v[base + off]
                nv += weight * gv
                nC += 4.0 * inv_dx * inv_dx * weight * gv.outer_product(dpos)
            xn = pp + dt * nv
            Ft = (ti.Matrix.identity(ti.f32, 3) + dt * nC) @ F[p]
            U, S, V = ti.svd(Ft)
            e = ti.Vector([ti.log(ti.max(S[i, i], sigma_min)) for i in ti.static(range(3))])
            tr = e.sum()
            dev = e - tr / 3.0
            dn = dev.norm()
            g = dn - ti.sqrt(2.0 / 3.0) * tau_y / (2.0 * mu)
            smin = ti.min(S[0, 0], S[1, 1], S[2, 2])
            Fe = Ft
            if g > 0.0 or smin < sigma_min:
                if g > 0.0:
                    e = e - g * dev / ti.max(dn, 1e-20)
                Fe = (
                    U
                    @ ti.Matrix([[ti.exp(e[0]), 0.0, 0.0], [0.0, ti.exp(e[1]), 0.0], [0.0, 0.0, ti.exp(e[2])]])
                    @ V.transpose()
                )
                e = ti.max(e, ti.log(sigma_min))
                tr = e.sum()
            dd = 2.0 * mu * e + lam * tr
            if ti.static(table_k >= 0):
                if xn[2] < 0.0:
                    vn = ti.max(-nv[2], 0.0) + (-xn[2]) / dt
                    tn = ti.sqrt(nv[0] ** 2 + nv[1] ** 2)
                    scale = 0.0
                    if tn > 0.0:
                        scale = ti.max(0.0, 1.0 - table_mu * vn / ti.max(tn, 1e-20))
                    nv = ti.Vector([nv[0] * scale, nv[1] * scale, ti.max(nv[2], 0.0)])
                    xn = ti.Vector([pp[0] + dt * nv[0], pp[1] + dt * nv[1], 0.0])
            for b in range(nb[None]):
                xn = push_out(pp, xn, bc[b] + bv[b] * tau_s, bc[b] + bv[b] * (tau_s + dt), bR[b], bh[b])
            x[p] = xn
            v[p] = nv
            C[p] = nC
            F[p] = Fe
            tau[p] = U @ ti.Matrix([[dd[0], 0.0, 0.0], [0.0, dd[1], 0.0], [0.0, 0.0, dd[2]]]) @ U.transpose()

    def set_boxes(frame) -> None:
        k = len(frame.friction)
        if k > MAX_BOXES:
            raise ValueError(f"{k} colliders; the Taichi squeeze holds {MAX_BOXES}")
        nb[None] = k
        pad = MAX_BOXES - k

        def padded(a, shape_):
            return np.concatenate(
                [np.asarray(a, np.float32).reshape((k,) + shape_), np.zeros((pad,) + shape_, np.float32)]
            )

        bc.from_numpy(padded(frame.center_m, (3,)))
        bR.from_numpy(padded(frame.R_world_box, (3, 3)))
        bh.from_numpy(padded(frame.half_extents_m, (3,)))
        bv.from_numpy(padded(frame.vel_m_s, (3,)))
        bw.from_numpy(padded(frame.omega_rad_s, (3,)))
        bmu.from_numpy(padded(frame.friction, ()))
        bface.from_numpy(np.concatenate([np.asarray(frame.inner_face, np.int32), -np.ones(pad, np.int32)]))

    def reset() -> None:
        x.from_numpy(problem.x0_m.astype(np.float32))
        v.from_numpy(np.zeros((n, 3), np.float32))
        C.from_numpy(np.zeros((n, 3, 3), np.float32))
        F.from_numpy(np.tile(np.eye(3, dtype=np.float32), (n, 1, 1)))
        tau.from_numpy(np.zeros((n, 3, 3), np.float32))

    def replay(frames_) -> int:
        count = 0
        for nk, dt, frame in frames_:
            set_boxes(frame)
            for s in range(nk):
                substep(float(dt), float(s * dt))
            count += nk
        ti.sync()
        return count

    reset()
    replay(frames[:2])  # compile
    reset()
    t = time.perf_counter()
    count = replay(frames)
    seconds = time.perf_counter() - t
    out = {"x_m": x.to_numpy().astype(float), "substeps": count, "seconds": seconds, "threads": threads}
    ti.reset()
    return out
