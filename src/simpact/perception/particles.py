"""Deformable objects as particles: a height-map volume fill and, for ropes, an ordered centreline.

Volume fill: the masked surface points are binned on an xy grid of the particle spacing; each cell keeps its
highest point; cells inside the footprint with no point (self-occlusion) take the nearest cell's height; then
every cell is filled with particles from the table up to its height. The spacing comes from the target
simulator's resolution (:func:`mpm_spacing`).

Rope: the centreline is the longest path of the minimum spanning tree of the (downsampled) points, resampled at
uniform arc length and smoothed. The FREE END rule: of the two ends, the free one is the end farther (in xy)
from every other object's points; if both are more than ``clear_m`` from everything, the end nearer the gripper
start. The returned centreline starts at the free end (index 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.sparse.csgraph import minimum_spanning_tree, shortest_path
from scipy.spatial import cKDTree
from scipy.spatial.distance import pdist, squareform


def mpm_spacing(grid_dx_m: float, particles_per_axis: int = 2) -> float:
    """Particle spacing for an MPM grid of cell size ``grid_dx_m`` (the usual 2 per axis, 8 per cell)."""
    return grid_dx_m / particles_per_axis


def fill_to_table(
    surface_points_world: np.ndarray, spacing_m: float, table_z_m: float = 0.0, max_particles: int = 200_000
) -> np.ndarray:
    """Particles (N, 3) filling the volume between the observed surface and the table (height-map fill)."""
    P = np.asarray(surface_points_world, float)
    lo = P[:, :2].min(0)
    ij = np.floor((P[:, :2] - lo) / spacing_m).astype(int)
    shape = tuple(ij.max(0) + 1)
    H = np.full(shape, -np.inf)
    np.maximum.at(H, (ij[:, 0], ij[:, 1]), P[:, 2] - table_z_m)
    seen = np.isfinite(H)
    foot = ndimage.binary_fill_holes(ndimage.binary_closing(seen, iterations=2, border_value=0) | seen)
    if (~seen & foot).any():
        _, (ni, nj) = ndimage.distance_transform_edt(~seen, return_indices=True)
        H = np.where(seen, H, H[ni, nj])
    H = np.where(foot, np.maximum(H, 0.0), 0.0)
    ci, cj = np.nonzero(foot)
    nz = np.floor(H[ci, cj] / spacing_m + 0.5).astype(int)
    total = int(nz.sum())
    if total > max_particles:
        raise ValueError(f"{total} particles exceed max_particles={max_particles}: increase spacing_m")
    k = np.repeat(np.arange(len(ci)), nz)
    layer = np.arange(total) - np.repeat(np.cumsum(nz) - nz, nz)
    x = lo[0] + (ci[k] + 0.5) * spacing_m
    y = lo[1] + (cj[k] + 0.5) * spacing_m
    z = table_z_m + (layer + 0.5) * spacing_m
    return np.column_stack([x, y, z])


@dataclass(frozen=True, eq=False)
class RopeCentreline:
    points_m: np.ndarray  # (K, 3) ordered, index 0 = the free end
    radius_m: float
    length_m: float
    free_end_index: int  # always 0 after reordering
    rule: str  # which clause of the free-end rule decided


def _voxel(P: np.ndarray, v: float) -> np.ndarray:
    key = np.floor(P / v).astype(np.int64)
    _, inv = np.unique(key, axis=0, return_inverse=True)
    inv = inv.ravel()
    out = np.zeros((inv.max() + 1, 3))
    np.add.at(out, inv, P)
    return out / np.bincount(inv)[:, None]


def rope_centreline(
    points_world: np.ndarray,
    spacing_m: float = 0.01,
    table_z_m: float = 0.0,
    others_world: np.ndarray | None = None,
    gripper_xy_m: np.ndarray | None = None,
    clear_m: float = 0.06,
) -> RopeCentreline:
    """Ordered centreline of a rope lying on the table (see the module docstring for the free-end rule)."""
    P = np.asarray(points_world, float)
    h = np.percentile(P[:, 2] - table_z_m, 95)
    radius = float(max(h / 2, 0.002))
    v = max(radius, 0.003)
    Q = _voxel(P, v)
    while len(Q) > 1500:
        v *= 1.4
        Q = _voxel(P, v)
    xy = Q[:, :2]
    mst = minimum_spanning_tree(squareform(pdist(xy)))
    d0 = shortest_path(mst, directed=False, indices=0)
    a = int(np.argmax(d0))
    da, pred = shortest_path(mst, directed=False, indices=a, return_predecessors=True)
    b = int(np.argmax(da))
    path = [b]
    while path[-1] != a:
        path.append(int(pred[path[-1]]))
    C = xy[path]
    # The tree path zigzags across the rope's width: centre the nodes (mean of the points within the rope's
    # width), resample at uniform arc length, and repeat once so the length is that of the centreline.
    tree = cKDTree(xy)
    R = C
    for _ in range(3):
        seg = np.linalg.norm(np.diff(R, axis=0), axis=1)
        s = np.concatenate([[0], np.cumsum(seg)])
        n = max(int(round(s[-1] / spacing_m)) + 1, 2)
        t = np.linspace(0, s[-1], n)
        R = np.column_stack([np.interp(t, s, R[:, 0]), np.interp(t, s, R[:, 1])])
        for i in range(1, n - 1):
            nb = tree.query_ball_point(R[i], max(2 * radius, spacing_m))
            if nb:
                R[i] = xy[nb].mean(0)
    seg = np.linalg.norm(np.diff(R, axis=0), axis=1)
    length = float(seg.sum())
    s = np.concatenate([[0], np.cumsum(seg)])
    n = max(int(round(length / spacing_m)) + 1, 2)
    t = np.linspace(0, length, n)
    R = np.column_stack([np.interp(t, s, R[:, 0]), np.interp(t, s, R[:, 1])])
    pts = np.column_stack([R, np.full(n, table_z_m + radius)])
    rule = "both ends clear; the end nearer the gripper start"
    flip = False
    if others_world is not None and len(others_world):
        ot = cKDTree(np.asarray(others_world, float)[:, :2])
        d_first, d_last = ot.query(R[0])[0], ot.query(R[-1])[0]
        if min(d_first, d_last) < clear_m:
            flip = d_last > d_first
            rule = "the end farther from other objects"
    if rule.startswith("both") and gripper_xy_m is not None:
        g = np.asarray(gripper_xy_m, float)[:2]
        flip = np.linalg.norm(R[-1] - g) < np.linalg.norm(R[0] - g)
    if flip:
        pts = pts[::-1].copy()
    return RopeCentreline(pts, radius, length, 0, rule)
