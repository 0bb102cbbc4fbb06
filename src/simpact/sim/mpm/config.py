"""``MPMConfig``: the MPM simulator's options, validated once (no Warp import here)."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from simpact.core.types import Frozen

Positive = Annotated[float, Field(gt=0)]


class MPMConfig(Frozen):
    """Options of the MLS-MPM simulator. Defaults are the measured choices for this CPU (see docs/mpm.md).

    ``backend``: "warp" (the production solver) or "numpy" (the vectorized reference, slow).
    ``device``: "auto" takes "cuda" when Warp sees a GPU, else "cpu"; or force "cpu" / "cuda" / "cuda:N".
    ``layout``: how the Warp solver launches a substep: "fused" (a frame of substeps in one single-threaded
    launch over the grid nodes the particles touch; the CPU's), "parallel" (three launches a substep, a thread
    per particle or node; the GPU's), "auto" picks by device. Both integrate the same scheme.
    ``max_sim_youngs_pa``: the *simulation stiffness*. Explicit MPM needs dt < dx / c with the wave speed
    c = sqrt((lambda + 2 mu) / rho); real Play-Doh or metal would force dt ~ 1e-6 s. Shape after a
    squeeze depends on the yield *strain*, not on E, so E is capped here and the yield stress scaled by the
    same factor (clamped so the body still carries its own weight).
    ``cfl``: dt = cfl * dx / c (and dt <= cfl * dx / v_max for the fastest commanded tool speed).
    ``time_scaling``: "quasi_static" simulates each waypoint segment in
    max(min_segment_s, path / quasi_static_speed_m_s) instead of its commanded duration when that is
    shorter; valid for rate-independent materials (plasticine, sand, elastic solids at low speed), where
    the final shape depends on the path and not on its speed. "real_time" simulates the commanded times.
    """

    backend: Literal["warp", "numpy"] = "warp"
    device: str = "auto"
    layout: Literal["auto", "fused", "parallel"] = "auto"
    # Hencky materials: b = F F^T's eigenvectors refined from the last substep's (a Jacobi sweep) instead of an SVD
    # of F each substep; the SVD is still taken where the sweep does not converge (docs/mpm.md).
    warm_eigen: bool = True
    particle_spacing_m: Positive | None = None  # None: twice each deformable's radius_m
    cells_per_spacing: Annotated[float, Field(gt=0.5, le=4)] = 2.0  # dx = cells_per_spacing * spacing
    grid_margin_cells: Annotated[int, Field(ge=3, le=32)] = 4
    max_cells_per_axis: Annotated[int, Field(ge=8, le=512)] = 96
    max_sim_youngs_pa: Positive = 2.0e4
    cfl: Annotated[float, Field(gt=0, le=1.0)] = 0.5
    dt_s: Positive | None = None  # force a time step (tests, benchmarks); None: from the CFL condition
    substeps_per_frame: Annotated[int, Field(ge=1, le=1000)] = 25
    time_scaling: Literal["quasi_static", "real_time"] = "quasi_static"
    quasi_static_speed_m_s: Positive = 0.25
    min_segment_s: Positive = 0.12
    settle_s: Annotated[float, Field(ge=0)] = 0.15  # sim time after the last waypoint with the tool still
    gravity: bool = True
    table: bool = True
    grid_damping_per_s: Annotated[float, Field(ge=0)] = 0.0  # extra to each material's own damping
    tool_friction: Annotated[float, Field(ge=0, le=5)] | None = None  # None: the gripper pads' finger_friction
    table_friction: Annotated[float, Field(ge=0, le=5)] | None = None  # None: the (first) material's friction
    include_palm: bool = True
    containers: tuple[str, ...] | None = None  # open-top boxes; None: boxes with height <= half their width
    # Frames in which every particle moved slower than this (the last frame simulated) and no moving collider
    # comes within reach are not simulated (the material sleeps); None simulates every frame.
    sleep_speed_m_s: Positive | None = 0.005
    max_speed_m_s: Positive = 20.0  # divergence guard: faster particles fail the rollout
    keypoint_voxel_m: Positive = 0.02
    screenshot_max_particles: Annotated[int, Field(ge=1)] = 4000
