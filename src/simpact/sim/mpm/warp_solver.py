"""The Warp MLS-MPM solver: state arrays on one grid and a device, advanced a frame of substeps at a time.

``WarpMPM`` has ``NumpyMPM``'s interface; the simulator builds one per rollout. It keeps the particles, the
grid and the colliders in Warp structs (``warp_types``) and launches the kernels of one of two layouts
(``warp_kernels``): "parallel" on a GPU, "fused" on the CPU, chosen by ``layout="auto"``. Only the divergence
counter and the frame's largest particle speed (two numbers) are read back, once per frame. Importing this
module imports Warp, so only ``simpact.sim.mpm.simulator`` imports it, lazily. The kernels and device functions
are re-exported here under the names they had when this module held them all.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from simpact.errors import ConfigError
from simpact.sim.mpm.numpy_reference import ToolFrame
from simpact.sim.mpm.problem import Grid, Problem, table_node_layer
from simpact.sim.mpm.warp_colliders import box_sdf, collide, node_colliders, push_out, push_out_boxes
from simpact.sim.mpm.warp_kernels import (
    fused_frame_kernel,
    g2p_kernel,
    g2p_serial,
    grid_kernel,
    grid_touched,
    p2g_kernel,
    p2g_touched,
    stress_kernel,
)
from simpact.sim.mpm.warp_material import (
    JACOBI_TOL,
    LOG_SIGMA_MIN,
    SIGMA_MIN,
    elastic_response,
    elastic_response_warm,
    elastic_update,
    hencky_projection,
    hencky_stress,
    jacobi_rotation,
    kirchhoff_stress,
)
from simpact.sim.mpm.warp_transfer import bspline_weights, finite3, g2p_particle, grid_node, p2g_particle, stencil_base
from simpact.sim.mpm.warp_types import Boxes, Nodes, Particles, Step, wp

__all__ = [
    "JACOBI_TOL",
    "LOG_SIGMA_MIN",
    "SIGMA_MIN",
    "Boxes",
    "Layout",
    "Nodes",
    "Particles",
    "Step",
    "WarpMPM",
    "box_sdf",
    "bspline_weights",
    "collide",
    "elastic_response",
    "elastic_response_warm",
    "elastic_update",
    "finite3",
    "fused_frame_kernel",
    "g2p_kernel",
    "g2p_particle",
    "g2p_serial",
    "grid_kernel",
    "grid_node",
    "grid_touched",
    "hencky_projection",
    "hencky_stress",
    "jacobi_rotation",
    "kirchhoff_stress",
    "node_colliders",
    "p2g_kernel",
    "p2g_particle",
    "p2g_touched",
    "push_out",
    "push_out_boxes",
    "resolve_device",
    "resolve_layout",
    "stencil_base",
    "stress_kernel",
    "wp",
]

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
        self.n = n = len(problem.mass_kg)
        f32 = np.float32
        P = self.particles = Particles()
        P.mass = wp.array(problem.mass_kg.astype(f32), dtype=float, device=d)
        P.vol = wp.array(problem.vol_m3.astype(f32), dtype=float, device=d)
        P.model = wp.array(problem.model.astype(np.int32), dtype=wp.int32, device=d)
        P.mu = wp.array(problem.mu_pa.astype(f32), dtype=float, device=d)
        P.lam = wp.array(problem.lam_pa.astype(f32), dtype=float, device=d)
        P.tau_y = wp.array(problem.yield_pa.astype(f32), dtype=float, device=d)
        P.alpha = wp.array(problem.dp_alpha.astype(f32), dtype=float, device=d)
        for name, dtype in (("x", wp.vec3), ("v", wp.vec3), ("C", wp.mat33), ("F", wp.mat33), ("tau", wp.mat33)):
            setattr(P, name, wp.zeros(n, dtype=dtype, device=d))
        P.plastic = wp.zeros(n, dtype=float, device=d)
        P.Uw = wp.zeros(n, dtype=wp.mat33, device=d)
        G = self.nodes = Nodes()
        G.m = wp.zeros(grid.shape, dtype=float, device=d)
        G.mv = wp.zeros(grid.shape, dtype=wp.vec3, device=d)
        G.v = wp.zeros(grid.shape, dtype=wp.vec3, device=d)
        G.origin = wp.vec3(*grid.origin_m.astype(f32))
        G.dx = float(grid.dx_m)
        G.shape = wp.vec3i(*grid.shape)
        self.bad = wp.zeros(1, dtype=wp.int32, device=d)
        self.vmax = wp.zeros(1, dtype=float, device=d)
        if self.layout == "fused":
            self.mark = wp.zeros(grid.shape, dtype=wp.int32, device=d)
            self.active = wp.zeros(int(np.prod(grid.shape)), dtype=wp.vec3i, device=d)
        self.gravity = wp.vec3(*problem.gravity_m_s2.astype(f32))
        self.static = ToolFrame.static(problem.static_boxes)
        self.boxes = Boxes()
        self._set_colliders(ToolFrame.empty())

    def _set_colliders(self, tools: ToolFrame) -> None:
        """Static boxes then the tool's, into arrays kept while the number of boxes stays (written in place)."""
        s, d = self.static, self.device
        fields = (
            (s.center_m, tools.center_m, wp.vec3, "c"),
            (s.R_world_box, tools.R_world_box, wp.mat33, "R"),
            (s.half_extents_m, tools.half_extents_m, wp.vec3, "h"),
            (s.vel_m_s, tools.vel_m_s, wp.vec3, "v"),
            (s.omega_rad_s, tools.omega_rad_s, wp.vec3, "w"),
            (s.friction, tools.friction, float, "mu"),
            (s.inner_face, tools.inner_face, wp.int32, "face"),
        )
        k = len(s.friction) + len(tools.friction)
        fresh = getattr(self, "_n_boxes", None) != k
        self._n_boxes = k
        for a, b, dtype, name in fields:
            arr = np.concatenate([a, b]).astype(np.int32 if dtype is wp.int32 else np.float32)
            if k == 0:  # Warp arrays of length 0 are fine; keep the right trailing shape
                arr = arr.reshape((0,) + np.shape(a)[1:])
            if fresh:
                setattr(self.boxes, name, wp.array(arr, dtype=dtype, device=d))
            elif k:
                getattr(self.boxes, name).assign(arr)

    def step_constants(self, dt: float) -> Step:
        """The constants of substeps of ``dt`` seconds (read at launch: ``max_speed`` may change in between)."""
        p = self.p
        S = Step()
        S.dt = float(dt)
        S.gravity = self.gravity
        S.damp = float(np.exp(-p.damping_per_s * dt))
        S.table = int(p.table)
        S.table_k = table_node_layer(self.g) if p.table else -1
        S.table_mu = float(p.table_friction)
        S.max_speed = self.max_speed
        S.warm = self.warm
        return S

    # --- state ------------------------------------------------------------------------------------------
    def set_state(self, x, v, C, F, plastic) -> None:
        f32, P = np.float32, self.particles
        P.x.assign(np.asarray(x, f32))
        P.v.assign(np.asarray(v, f32))
        P.C.assign(np.asarray(C, f32))
        P.F.assign(np.asarray(F, f32))
        P.plastic.assign(np.asarray(plastic, f32))
        self.bad.zero_()
        wp.launch(stress_kernel, dim=self.n, inputs=[P], device=self.device)

    def get_state(self) -> dict[str, np.ndarray]:
        P = self.particles
        return {name: getattr(P, name).numpy().astype(float) for name in ("x", "v", "C", "F", "plastic")}

    def positions(self) -> np.ndarray:
        return self.particles.x.numpy().astype(float)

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
        P, G, B, S, d = self.particles, self.nodes, self.boxes, self.step_constants(dt), self.device
        if self.layout == "fused":
            inputs = [int(n_substeps), P, G, S, B, self.mark, self.active, self.bad, self.vmax]
            wp.launch(fused_frame_kernel, dim=1, inputs=inputs, device=d)
            return
        for k in range(n_substeps):
            tau_s = float(k * dt)
            wp.launch(p2g_kernel, dim=self.n, inputs=[P, G, S.dt], device=d)
            wp.launch(grid_kernel, dim=self.g.shape, inputs=[G, S, tau_s, B], device=d)
            wp.launch(g2p_kernel, dim=self.n, inputs=[P, G, S, tau_s, B, self.bad, self.vmax], device=d)

    def grid_mass_after_p2g(self, dt: float) -> np.ndarray:
        """Grid node masses after one P2G from the current state (for the mass-conservation check)."""
        G = self.nodes
        wp.launch(p2g_kernel, dim=self.n, inputs=[self.particles, G, float(dt)], device=self.device)
        m = G.m.numpy().astype(float).ravel()
        G.m.zero_()
        G.mv.zero_()
        return m
