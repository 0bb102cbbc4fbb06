"""Scene -> MPM problem: particles with per-particle material parameters, static colliders, time step, grid.

Pure numpy, shared by the Warp solver and the numpy reference so both integrate the same discrete problem.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import cast

import numpy as np

from simpact.core import geometry as geo
from simpact.core.scene import DeformableObject, Material, SceneSpec
from simpact.errors import ConfigError
from simpact.sim import gripper_geometry as gg
from simpact.sim.mpm.config import MPMConfig

# Constitutive model ids used by both solvers.
FIXED_COROTATED, VON_MISES, DRUCKER_PRAGER = 0, 1, 2
MODEL_ID = {
    "jelly": FIXED_COROTATED,
    "foam": FIXED_COROTATED,
    "metal": VON_MISES,
    "plasticine": VON_MISES,
    "sand": DRUCKER_PRAGER,
}
# Yield strain used when a plastic material gives no yield stress (plasticine yields early, metal late).
DEFAULT_YIELD_STRAIN = {"plasticine": 0.04, "metal": 0.1}
DEFAULT_FRICTION_ANGLE_DEG = 30.0


@dataclass(frozen=True)
class Box:
    """An oriented box collider (world frame): centre (3,), rotation (3, 3), half extents (3,), friction.

    ``inner_face`` (2 * axis + (1 if +)) is the face whose normal grid nodes inside the box take (a jaw's
    face toward the other jaw); -1: the nearest face. A thin jaw's far half would otherwise turn the normal
    around and drag the material along when the jaw opens.
    """

    center_m: np.ndarray
    R_world_box: np.ndarray
    half_extents_m: np.ndarray
    friction: float
    inner_face: int = -1
    owner: str = ""  # the scene object this collider belongs to (contact reporting)


@dataclass(frozen=True)
class Grid:
    """A regular grid: node (i, j, k) sits at origin_m + dx_m * (i, j, k); ``shape`` nodes per axis."""

    origin_m: np.ndarray  # (3,)
    dx_m: float
    shape: tuple[int, int, int]

    @property
    def upper_m(self) -> np.ndarray:
        return self.origin_m + self.dx_m * (np.array(self.shape) - 1)


@dataclass(frozen=True, eq=False)
class Problem:
    """Everything constant over a rollout except the moving tool: particles' parameters, colliders, dt."""

    names: tuple[str, ...]
    ranges: tuple[tuple[int, int], ...]  # particle index range of each named deformable
    x0_m: np.ndarray  # (N, 3) rest positions
    mass_kg: np.ndarray  # (N,)
    vol_m3: np.ndarray  # (N,)
    model: np.ndarray  # (N,) int32 constitutive model id
    mu_pa: np.ndarray  # (N,)
    lam_pa: np.ndarray  # (N,)
    yield_pa: np.ndarray  # (N,) von Mises yield (Kirchhoff) stress
    dp_alpha: np.ndarray  # (N,) Drucker-Prager cone coefficient
    damping_per_s: float
    spacing_m: float
    dx_m: float
    dt_s: float
    dt_cfl_s: float
    wave_speed_m_s: float
    gravity_m_s2: np.ndarray  # (3,)
    table: bool
    table_friction: float
    tool_friction: float
    static_boxes: tuple[Box, ...] = field(default_factory=tuple)
    rgba: tuple[tuple[float, float, float, float], ...] = ()


def table_node_layer(grid: Grid) -> int:
    """Index k of the grid's node layer at z = 0 (``make_grid`` puts the table plane on a node layer).

    The table acts on this layer and every layer below it. The index is computed here, in float64, because
    a float32 comparison of the node height with 0 misses the layer by rounding.
    """
    return int(round(-float(grid.origin_m[2]) / grid.dx_m))


def effective_material(mat: Material, cfg: MPMConfig, column_height_m: float) -> tuple[float, float, float]:
    """(E, nu, yield stress) used in simulation: E capped at the simulation stiffness, yield scaled with it."""
    E = min(mat.youngs_modulus_pa, cfg.max_sim_youngs_pa)
    scale = E / mat.youngs_modulus_pa
    tau_y = 0.0
    if mat.model in DEFAULT_YIELD_STRAIN:
        tau_y = (mat.yield_stress_pa * scale) if mat.yield_stress_pa else DEFAULT_YIELD_STRAIN[mat.model] * E
        # The body must carry its own weight: yield above 4x the hydrostatic stress at its base.
        tau_y = max(tau_y, 4.0 * mat.density_kg_m3 * 9.81 * column_height_m)
    return E, mat.poisson_ratio, tau_y


def wave_speed(E: float, nu: float, rho: float) -> float:
    """P-wave speed sqrt((lambda + 2 mu) / rho), the fastest signal in a linear elastic solid (m/s)."""
    return math.sqrt(E * (1 - nu) / ((1 + nu) * (1 - 2 * nu)) / rho)


def mpm_deformables(scene: SceneSpec) -> list[DeformableObject]:
    objs = [d for d in scene.deformables if d.solver == "mpm"]
    for d in objs:
        if d.material.model not in MODEL_ID:
            raise ConfigError(
                f"deformable '{d.name}': material '{d.material.model}' is not an MPM material; "
                f"use one of {sorted(MODEL_ID)} or solver='pd' for ropes"
            )
    return objs


def container_names(scene: SceneSpec, cfg: MPMConfig) -> set[str]:
    if cfg.containers is not None:
        return set(cfg.containers)
    return {o.name for o in scene.objects if o.shape == "box" and o.size_m[2] <= 0.5 * min(o.size_m[:2])}


def convex_part_boxes(scene: SceneSpec, obj, friction: float) -> list[Box]:
    """One oriented box collider (world frame) per convex part of a mesh object: each part's minimum-volume
    oriented bounding box (exact for box parts, such as a perceived container's floor, walls, ramp and wings)."""
    import trimesh

    T_world_obj = geo.make_transform(geo.quat_to_matrix(obj.pose.q), obj.pose.p)
    out = []
    for rel in obj.convex_parts:
        path = scene.resolve(rel)
        if not path.exists():
            raise ConfigError(
                f"object '{obj.name}': convex part {path} does not exist; load the scene from its "
                "directory (SceneSpec.load) or set base_dir"
            )
        obb = cast(trimesh.Trimesh, trimesh.load(path, force="mesh")).bounding_box_oriented
        T = T_world_obj @ np.asarray(obb.primitive.transform, float)
        out.append(Box(T[:3, 3], T[:3, :3], np.asarray(obb.primitive.extents, float) / 2, friction))
    return out


def static_boxes(scene: SceneSpec, cfg: MPMConfig, friction: float) -> tuple[Box, ...]:
    """Rigid objects as static colliders: containers as floor + four walls, meshes with convex parts as one box
    per part, other shapes as solid boxes. Each collider's friction is the lower of ``friction`` (the
    deformable's) and its object's (the object-object rule of docs/contacts.md)."""
    boxes: list[Box] = []
    open_top = container_names(scene, cfg)
    deformable_friction = friction
    for o in scene.objects:
        friction = min(deformable_friction, o.friction)
        first = len(boxes)
        R = geo.quat_to_matrix(o.pose.q)
        c = o.pose.p
        h = np.array(o.size_m) / 2
        if o.name in open_top:
            t = min(o.wall_thickness_m, 0.45 * min(o.size_m))
            parts = [(np.array([0, 0, -h[2] + t / 2]), np.array([h[0], h[1], t / 2]))]
            for ax in (0, 1):
                for s in (-1.0, 1.0):
                    off = np.zeros(3)
                    off[ax] = s * (h[ax] - t / 2)
                    he = h.copy()
                    he[ax] = t / 2
                    parts.append((off, he))
            boxes += [Box(c + R @ off, R, he, friction) for off, he in parts]
        elif o.shape == "mesh" and o.convex_parts:
            boxes += convex_part_boxes(scene, o, friction)
        else:
            # Cylinders, spheres, bowls and meshes without convex parts are approximated by their bounding box.
            boxes.append(Box(c, R, h, friction))
        boxes[first:] = [replace(b, owner=o.name) for b in boxes[first:]]
    return tuple(boxes)


def build_problem(scene: SceneSpec, cfg: MPMConfig) -> Problem:
    objs = mpm_deformables(scene)
    if not objs:
        raise ConfigError("the scene has no deformable with solver='mpm'; add one or use another simulator")
    spacing = cfg.particle_spacing_m or min(2 * d.radius_m for d in objs)
    dx = cfg.cells_per_spacing * spacing
    xs, ms, vs, model, mu, lam, ty, al, ranges, rgba = [], [], [], [], [], [], [], [], [], []
    c_max, damping = 0.0, 0.0
    n0 = 0
    for d in objs:
        P = d.points
        n = len(P)
        vol_p = (2 * d.radius_m) ** 3
        mat = d.material
        height = float(P[:, 2].max() - P[:, 2].min()) + 2 * d.radius_m
        E, nu, tau_y = effective_material(mat, cfg, height)
        rho = mat.density_kg_m3
        m_p = (d.total_mass_kg / n) if d.total_mass_kg else rho * vol_p
        rho_eff = m_p / vol_p
        phi = math.radians(mat.friction_angle_deg if mat.friction_angle_deg is not None else DEFAULT_FRICTION_ANGLE_DEG)
        sphi = math.sin(phi)
        xs.append(P)
        ms.append(np.full(n, m_p))
        vs.append(np.full(n, vol_p))
        model.append(np.full(n, MODEL_ID[mat.model], np.int32))
        mu.append(np.full(n, E / (2 * (1 + nu))))
        lam.append(np.full(n, E * nu / ((1 + nu) * (1 - 2 * nu))))
        ty.append(np.full(n, tau_y))
        al.append(np.full(n, math.sqrt(2 / 3) * 2 * sphi / (3 - sphi)))
        ranges.append((n0, n0 + n))
        rgba.append(d.rgba)
        n0 += n
        c_max = max(c_max, wave_speed(E, nu, rho_eff))
        damping = max(damping, mat.damping)
    v_tool = cfg.quasi_static_speed_m_s if cfg.time_scaling == "quasi_static" else 0.5
    dt_cfl = cfg.cfl * dx / (c_max + v_tool)
    friction = objs[0].material.friction
    return Problem(
        names=tuple(d.name for d in objs),
        ranges=tuple(ranges),
        x0_m=np.concatenate(xs).astype(float),
        mass_kg=np.concatenate(ms),
        vol_m3=np.concatenate(vs),
        model=np.concatenate(model),
        mu_pa=np.concatenate(mu),
        lam_pa=np.concatenate(lam),
        yield_pa=np.concatenate(ty),
        dp_alpha=np.concatenate(al),
        damping_per_s=damping + cfg.grid_damping_per_s,
        spacing_m=spacing,
        dx_m=dx,
        dt_s=cfg.dt_s or dt_cfl,
        dt_cfl_s=dt_cfl,
        wave_speed_m_s=c_max,
        gravity_m_s2=np.array(scene.gravity_m_s2, float) if cfg.gravity else np.zeros(3),
        table=cfg.table,
        # Contact friction as in every simpact solver (docs/contacts.md): the deformable's own against the table
        # (one grid boundary, so the first MPM body's), the pads' against the gripper.
        table_friction=cfg.table_friction if cfg.table_friction is not None else friction,
        tool_friction=cfg.tool_friction if cfg.tool_friction is not None else scene.gripper.finger_friction,
        static_boxes=static_boxes(scene, cfg, friction),
        rgba=tuple(rgba),
    )


def tool_boxes(problem: Problem, pos_m, quat_wxyz, width_m: float, tool: gg.Tool, palm: bool) -> list[Box]:
    """The moving colliders for a TCP pose: the two jaws (and the palm) of the shared gripper geometry."""
    # finger_boxes lists the +y jaw first: its inner face is -y (2), the other jaw's +y (3).
    out = [
        Box(*close_table_gap(b.center_m, b.R_world_box, b.half_extents_m, problem), problem.tool_friction, face)
        for b, face in zip(gg.finger_boxes(pos_m, quat_wxyz, width_m, tool), (2, 3))
    ]
    if palm:
        R = geo.quat_to_matrix(np.asarray(quat_wxyz, float))
        c = np.asarray(pos_m, float) + R @ np.array([0.0, 0.0, gg.PALM_Z_CENTER_M])
        out.append(Box(c, R, np.array(gg.PALM_HALF_EXTENTS_M), problem.tool_friction))
    return out


def close_table_gap(
    center_m, R_world_box, half_extents_m, problem: Problem
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(centre, R, half extents) of a jaw, its vertical extent reaching down to the table when its lower edge is
    less than one particle spacing above it. No particle fits through such a gap (in the lab the dough's
    collision spheres cannot either), but the grid sees the jaw only within a quarter cell, so a jaw 3 mm up on
    a 12 mm grid let the bottom layer stream under it and the squeezed dough spread sideways."""
    c, R, h = np.asarray(center_m, float), np.asarray(R_world_box, float), np.asarray(half_extents_m, float)
    a = int(np.argmax(np.abs(R[2])))
    if not problem.table or abs(R[2, a]) < 0.9:
        return c, R, h
    gap = float(c[2] - h[a] * abs(R[2, a]))
    if not 0.0 < gap < problem.spacing_m:
        return c, R, h
    h = h.copy()
    h[a] += 0.5 * gap / abs(R[2, a])
    return c - np.array([0.0, 0.0, 0.5 * gap]), R, h


def _box_corners(b: Box) -> np.ndarray:
    s = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float)
    return b.center_m + (s * b.half_extents_m) @ b.R_world_box.T


def make_grid(problem: Problem, x_m: np.ndarray, tool_corners_m: np.ndarray, cfg: MPMConfig) -> Grid:
    """The smallest grid over the particles, the tool where it can reach them, and the containers, + margin.

    The tool counts only below the particles' top plus a margin (above it, it cannot touch them). On the
    table the sides get an extra margin of the particles' height (room to slump). The table plane z = 0
    falls on a node layer. Each axis is capped at ``max_cells_per_axis`` around the particles.
    """
    dx = problem.dx_m
    lo, hi = x_m.min(axis=0), x_m.max(axis=0)
    z_reach = hi[2] + 3 * dx
    pts = [x_m]
    if len(tool_corners_m):
        low = tool_corners_m[tool_corners_m[:, 2] <= z_reach]
        if len(low):
            pts.append(low)
    for b in problem.static_boxes:
        corners = _box_corners(b)
        # Only colliders near the particles or the tool's low path matter.
        all_lo = np.min([p.min(axis=0) for p in pts], axis=0) - 0.1
        all_hi = np.max([p.max(axis=0) for p in pts], axis=0) + 0.1
        if np.all(corners.max(axis=0) >= all_lo) and np.all(corners.min(axis=0) <= all_hi):
            pts.append(corners)
    P = np.concatenate(pts)
    m = cfg.grid_margin_cells * dx
    # Material resting on the table can slump sideways by about its own height (a sand column's flanks):
    # the grid's side walls, 2 cells in from its edge, must not catch it.
    spread = max(0.0, float(hi[2])) if problem.table and np.any(problem.gravity_m_s2) else 0.0
    m_xy = np.array([m + spread, m + spread, m])
    glo = P.min(axis=0) - m_xy
    ghi = P.max(axis=0) + m_xy
    ghi[2] = min(ghi[2], z_reach + m)
    if problem.table:
        glo[2] = -cfg.grid_margin_cells * dx
    glo[2] = min(glo[2], lo[2] - m)
    ghi = np.maximum(ghi, hi + m)
    shape = []
    origin = np.empty(3)
    for a in range(3):
        n = int(math.ceil((ghi[a] - glo[a]) / dx)) + 1
        o = glo[a]
        if n > cfg.max_cells_per_axis:
            n = cfg.max_cells_per_axis
            mid = 0.5 * (lo[a] + hi[a])
            o = max(mid - 0.5 * (n - 1) * dx, glo[a])
        if a == 2 and problem.table:
            o = -math.ceil(-o / dx) * dx  # z = 0 on a node layer
            n = max(n, int(math.ceil((hi[2] + m - o) / dx)) + 1)
        origin[a] = o
        shape.append(n)
    return Grid(origin_m=origin, dx_m=dx, shape=(shape[0], shape[1], shape[2]))
