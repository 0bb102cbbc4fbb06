"""Points on the surfaces of a compiled MuJoCo model's geoms, in the world frame: what a Chamfer distance between a
perceived scene and a benchmark's ground truth compares.

numpy and mujoco only, so that a bridge server (in a benchmark's own venv, importing nothing from simpact) loads it
by path as it loads ``wire.py``; the benchmarks import it as ``simpact.worlds.bridge.surface``.
"""

from __future__ import annotations

import numpy as np

MAX_POINTS = 20_000  # per geom


def _mesh_points(m, g: int, spacing_m: float, rng: np.random.Generator) -> np.ndarray:
    mid = m.geom_dataid[g]
    V = m.mesh_vert[m.mesh_vertadr[mid] : m.mesh_vertadr[mid] + m.mesh_vertnum[mid]]
    F = m.mesh_face[m.mesh_faceadr[mid] : m.mesh_faceadr[mid] + m.mesh_facenum[mid]]
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    if area.sum() <= 0:
        return np.zeros((0, 3))
    n = int(min(MAX_POINTS, max(1, area.sum() / spacing_m**2)))
    tri = rng.choice(len(F), n, p=area / area.sum())
    r1, r2 = np.sqrt(rng.random(n)), rng.random(n)
    return (1 - r1)[:, None] * a[tri] + (r1 * (1 - r2))[:, None] * b[tri] + (r1 * r2)[:, None] * c[tri]


def _box_points(half: np.ndarray, spacing_m: float) -> np.ndarray:
    faces = []
    for ax in range(3):
        o = [i for i in range(3) if i != ax]
        u = np.linspace(-half[o[0]], half[o[0]], max(2, int(2 * half[o[0]] / spacing_m) + 1))
        w = np.linspace(-half[o[1]], half[o[1]], max(2, int(2 * half[o[1]] / spacing_m) + 1))
        A, B = np.meshgrid(u, w)
        for sign in (-1, 1):
            Q = np.zeros((A.size, 3))
            Q[:, ax], Q[:, o[0]], Q[:, o[1]] = sign * half[ax], A.ravel(), B.ravel()
            faces.append(Q)
    return np.concatenate(faces)


def _round_points(kind: str, size: np.ndarray, spacing_m: float, rng: np.random.Generator) -> np.ndarray:
    """A cylinder's, capsule's, sphere's or ellipsoid's surface (MuJoCo's sizes: radius, half height / radii)."""
    if kind in ("sphere", "ellipsoid"):
        radii = np.full(3, size[0]) if kind == "sphere" else np.asarray(size[:3], float)
        area = 4 * np.pi * float(np.mean(radii)) ** 2
        v = rng.normal(size=(int(min(MAX_POINTS, max(8, area / spacing_m**2))), 3))
        return v / np.linalg.norm(v, axis=1, keepdims=True) * radii
    r, h = float(size[0]), float(size[1])
    n_side = int(min(MAX_POINTS, max(8, 2 * np.pi * r * 2 * h / spacing_m**2)))
    th = rng.uniform(0, 2 * np.pi, n_side)
    side = np.column_stack([r * np.cos(th), r * np.sin(th), rng.uniform(-h, h, n_side)])
    n_cap = int(min(MAX_POINTS, max(8, (2 if kind == "capsule" else 1) * np.pi * r**2 / spacing_m**2)))
    if kind == "capsule":
        v = rng.normal(size=(2 * n_cap, 3))
        v = v / np.linalg.norm(v, axis=1, keepdims=True) * r
        v[:, 2] += np.where(v[:, 2] >= 0, h, -h)
        return np.vstack([side, v])
    rr, tc = r * np.sqrt(rng.uniform(0, 1, 2 * n_cap)), rng.uniform(0, 2 * np.pi, 2 * n_cap)
    caps = np.column_stack([rr * np.cos(tc), rr * np.sin(tc), np.where(np.arange(2 * n_cap) % 2 == 0, h, -h)])
    return np.vstack([side, caps])


def geom_surface_points(m, d, g: int, spacing_m: float, rng: np.random.Generator) -> np.ndarray:
    """About one sample per ``spacing_m`` squared of geom ``g``'s surface, world frame (N, 3). Planes, heightfields
    and SDF geoms give none."""
    import mujoco

    t = int(m.geom_type[g])
    G = mujoco.mjtGeom
    if t == G.mjGEOM_MESH:
        P = _mesh_points(m, g, spacing_m, rng)
    elif t == G.mjGEOM_BOX:
        P = _box_points(np.asarray(m.geom_size[g], float), spacing_m)
    elif t in (G.mjGEOM_CYLINDER, G.mjGEOM_CAPSULE, G.mjGEOM_SPHERE, G.mjGEOM_ELLIPSOID):
        kind = {G.mjGEOM_CYLINDER: "cylinder", G.mjGEOM_CAPSULE: "capsule", G.mjGEOM_SPHERE: "sphere"}.get(
            t, "ellipsoid"
        )
        P = _round_points(kind, np.asarray(m.geom_size[g], float), spacing_m, rng)
    else:
        return np.zeros((0, 3))
    return P @ d.geom_xmat[g].reshape(3, 3).T + d.geom_xpos[g]


def bodies_surface_points(
    m, d, bodies: set[int], *, collision: bool, spacing_m: float = 0.003, max_points: int = 6000, seed: int = 0
) -> np.ndarray:
    """The surface points of the collision geoms (or, with ``collision=False``, the visual ones: no contacts,
    group 1) of ``bodies``, at most ``max_points``, world frame."""
    rng = np.random.default_rng(seed)
    geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] in bodies]
    coll = [g for g in geoms if m.geom_contype[g] or m.geom_conaffinity[g]]
    chosen = coll if collision else [g for g in geoms if g not in coll and m.geom_group[g] == 1]
    parts = [geom_surface_points(m, d, g, spacing_m, rng) for g in chosen]
    P = np.concatenate(parts) if parts else np.zeros((0, 3))
    if len(P) > max_points:
        P = P[rng.choice(len(P), max_points, replace=False)]
    return P
