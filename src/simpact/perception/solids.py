"""Closed surfaces from the visible points of one object standing on its support, and their convex pieces.

Two completions, both extruded down to the support (the hidden underside of an object standing on a surface):

- :func:`revolved_mesh` for a round object (a can, a bottle, a jar): a vertical axis fitted to the side points,
  then the radial height profile (the highest point at each distance from the axis) revolved about it;
- :func:`mirrored_heightfield_mesh` for anything else: a height map of the visible points, with the cells the
  camera could not see filled from the points mirrored about the vertical plane through the centre that faces the
  camera, where the mirrored column would indeed be hidden behind what was seen (space carving by the view rays).

:func:`convex_pieces` decomposes a concave result with CoACD for MuJoCo's collision (which only collides convex
geoms); :func:`surface_distances_m` measures how far observed points lie from a surface.
"""

from __future__ import annotations

import logging
import warnings

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from simpact.core import geometry as geo

log = logging.getLogger(__name__)


def fit_vertical_axis(
    points_world: np.ndarray, support_z_m: float, slice_m: float = 0.005, iterations: int = 3, min_points: int = 15
) -> tuple[np.ndarray, float]:
    """The xy (2,) of the vertical axis of a round object from its visible points (N, 3), and its outer radius.

    Each horizontal slice of a surface of revolution is an arc of a circle about the axis, whatever its radius:
    a Kasa fit with one shared centre and one radius term per slice is linear. Points off their slice's circle
    (a lid seen from above, a handle) are dropped between passes. The outer radius is the largest slice radius
    (slices of ``min_points`` or more, median over three neighbouring slices): a least-squares radius, not the
    silhouette's extreme, which depth noise widens.
    """
    P = np.asarray(points_world, float)
    k = np.floor((P[:, 2] - support_z_m) / slice_m).astype(int)
    k -= k.min()
    keep = np.ones(len(P), bool)
    c = P[:, :2].mean(0)
    r_slice = np.full(k.max() + 1, np.nan)
    for _ in range(iterations):
        used, kk = np.unique(k[keep], return_inverse=True)
        A = np.zeros((int(keep.sum()), 2 + len(used)))
        A[:, :2] = 2 * P[keep, :2]
        A[np.arange(len(kk)), 2 + kk] = 1.0
        sol = np.linalg.lstsq(A, (P[keep, :2] ** 2).sum(1), rcond=None)[0]
        c = sol[:2]
        r_slice = np.full(k.max() + 1, np.nan)
        r_slice[used] = np.sqrt(np.maximum(sol[2:] + c @ c, 0.0))
        resid = np.abs(np.linalg.norm(P[:, :2] - c, axis=1) - r_slice[k])
        resid[np.isnan(resid)] = np.inf
        new = resid < max(0.003, 2.5 * float(np.median(resid[keep])))
        if new.sum() < 20:
            break
        keep = new
    counts = np.bincount(k[keep], minlength=len(r_slice))
    r = np.where(counts >= min_points, r_slice, np.nan)
    with warnings.catch_warnings():  # slices too sparse to count have no radius
        warnings.simplefilter("ignore", RuntimeWarning)
        smooth = np.nanmedian(np.stack([np.roll(r, -1), r, np.roll(r, 1)]), axis=0)
    smooth[~np.isfinite(r)] = np.nan
    R = (
        float(np.nanmax(smooth))
        if np.isfinite(smooth).any()
        else float(np.percentile(np.linalg.norm(P[:, :2] - c, axis=1), 98))
    )
    return c, R


def radial_profile(
    points_world: np.ndarray, axis_xy: np.ndarray, radius_m: float, support_z_m: float, ring_m: float = 0.003
) -> tuple[np.ndarray, np.ndarray]:
    """(radii (K,), heights above the support (K,)): the top of a round object at each distance from its axis, out
    to ``radius_m``. A ring with no point takes its neighbours' height, and the profile is the median over three
    rings (a stray point on the rim is not a spike).
    """
    P = np.asarray(points_world, float)
    rho = np.linalg.norm(P[:, :2] - axis_xy, axis=1)
    h = P[:, 2] - support_z_m
    R = float(radius_m)
    n = max(int(np.ceil(R / ring_m)), 2)
    edges = np.linspace(0.0, R, n + 1)
    idx = np.clip(np.searchsorted(edges, rho, side="right") - 1, 0, n - 1)  # beyond R: the outer ring (noise)
    H = np.full(n, np.nan)
    for i in range(n):
        z = h[idx == i]
        if len(z) >= 3:
            H[i] = float(np.percentile(z, 95))
    ok = np.isfinite(H)
    centres = (edges[:-1] + edges[1:]) / 2
    if not ok.any():
        H[:] = float(np.percentile(h, 95))
    else:
        H = np.interp(centres, centres[ok], H[ok])
    H = ndimage.median_filter(H, size=3, mode="nearest")
    return np.concatenate([centres, [R]]), np.concatenate([H, [H[-1]]])


def revolved_mesh(
    points_world: np.ndarray, support_z_m: float, ring_m: float = 0.003, sections: int = 48
) -> tuple[object, np.ndarray]:
    """A closed solid of revolution (trimesh, world frame) and its axis xy (2,); see the module docstring."""
    import trimesh

    c, R = fit_vertical_axis(points_world, support_z_m)
    radii, heights = radial_profile(points_world, c, R, support_z_m, ring_m)
    heights = np.maximum(heights, 1e-3)
    # From the axis along the support, up the outer wall, inwards along the top, back to the axis.
    outline = np.vstack([[0.0, 0.0], [radii[-1], 0.0], np.column_stack([radii, heights])[::-1], [0.0, heights[0]]])
    mesh = trimesh.creation.revolve(outline, sections=sections)
    mesh.apply_translation([c[0], c[1], support_z_m])
    return mesh, c


def heightfield_mesh(heights_m: np.ndarray, cell_m: float, origin_xy_m: np.ndarray):
    """A watertight trimesh of the columns of a height map: ``heights_m`` (nx, ny), NaN where empty, cell (i, j)
    spanning ``origin + cell * [i, i+1] x [j, j+1]`` and z from 0 up to its height.

    The top surface runs through the grid's nodes at the mean height of the occupied cells around each node,
    straight walls close it along the occupied region's outline, a flat bottom at z = 0 below. Cells that touch only
    at a corner are joined first (a shared corner would leave an edge on four faces).
    """
    import trimesh

    Hm = join_corner_pinches(np.asarray(heights_m, float))
    occ = np.isfinite(Hm)
    nx, ny = occ.shape
    pad = np.pad(np.where(occ, Hm, 0.0), 1)
    cnt = np.pad(occ.astype(float), 1)
    s = pad[:-1, :-1] + pad[1:, :-1] + pad[:-1, 1:] + pad[1:, 1:]  # (nx+1, ny+1): sums around each node
    c = cnt[:-1, :-1] + cnt[1:, :-1] + cnt[:-1, 1:] + cnt[1:, 1:]
    node_h = np.where(c > 0, s / np.maximum(c, 1), 0.0)
    gx, gy = np.meshgrid(np.arange(nx + 1), np.arange(ny + 1), indexing="ij")
    xy = origin_xy_m + cell_m * np.column_stack([gx.ravel(), gy.ravel()])
    nn = (nx + 1) * (ny + 1)
    V = np.vstack([np.column_stack([xy, node_h.ravel()]), np.column_stack([xy, np.zeros(nn)])])

    def node(i, j):
        return i * (ny + 1) + j

    F = []
    ci, cj = np.nonzero(occ)
    a, b, cc, d = node(ci, cj), node(ci + 1, cj), node(ci + 1, cj + 1), node(ci, cj + 1)
    F += [np.column_stack([a, b, cc]), np.column_stack([a, cc, d])]  # top, counter-clockwise from above
    F += [np.column_stack([a + nn, cc + nn, b + nn]), np.column_stack([a + nn, d + nn, cc + nn])]  # bottom
    occ_p = np.pad(occ, 1)
    for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        nb = occ_p[1 + di : nx + 1 + di, 1 + dj : ny + 1 + dj]
        wi, wj = np.nonzero(occ & ~nb)
        # The cell's edge facing the empty neighbour, ordered so that the wall's normal points out of the cell.
        if (di, dj) == (1, 0):
            p, q = node(wi + 1, wj), node(wi + 1, wj + 1)
        elif (di, dj) == (-1, 0):
            p, q = node(wi, wj + 1), node(wi, wj)
        elif (di, dj) == (0, 1):
            p, q = node(wi + 1, wj + 1), node(wi, wj + 1)
        else:
            p, q = node(wi, wj), node(wi + 1, wj)
        F += [np.column_stack([p, p + nn, q + nn]), np.column_stack([p, q + nn, q])]
    mesh = trimesh.Trimesh(V, np.vstack(F), process=True)
    mesh.remove_unreferenced_vertices()
    return mesh


def join_corner_pinches(heights_m: np.ndarray) -> np.ndarray:
    """Fill one empty cell of every 2x2 block whose occupied cells touch only at the corner (mean height)."""
    H = np.array(heights_m, float)
    for _ in range(8):
        occ = np.isfinite(H)
        a, b, c, d = occ[:-1, :-1], occ[1:, :-1], occ[:-1, 1:], occ[1:, 1:]
        diag1 = a & d & ~b & ~c
        diag2 = b & c & ~a & ~d
        if not (diag1.any() or diag2.any()):
            break
        for i, j in zip(*np.nonzero(diag1), strict=True):
            H[i + 1, j] = (H[i, j] + H[i + 1, j + 1]) / 2
        for i, j in zip(*np.nonzero(diag2), strict=True):
            if np.isfinite(H[i, j]):  # filled by an overlapping block this pass
                continue
            H[i, j] = (H[i + 1, j] + H[i, j + 1]) / 2
    return H


def _cell_heights(L: np.ndarray, z: np.ndarray, origin: np.ndarray, cell: float, shape: tuple[int, int]) -> np.ndarray:
    """Per cell the 95th percentile height of the points in it (NaN for none): the top, not a noisy spike."""
    ij = np.floor((L - origin) / cell).astype(int)
    ok = (ij[:, 0] >= 0) & (ij[:, 0] < shape[0]) & (ij[:, 1] >= 0) & (ij[:, 1] < shape[1])
    flat = ij[ok, 0] * shape[1] + ij[ok, 1]
    zs = z[ok]
    out = np.full(shape[0] * shape[1], np.nan)
    order = np.lexsort((zs, flat))
    flat, zs = flat[order], zs[order]
    starts = np.flatnonzero(np.r_[True, flat[1:] != flat[:-1]])
    ends = np.r_[starts[1:], len(flat)]
    pick = starts + np.floor(0.95 * (ends - starts - 1)).astype(int)
    out[flat[starts]] = zs[pick]
    return out.reshape(shape)


class DepthView:
    """The depth image as evidence of free space: which points the camera saw past, and which lie hidden.

    ``camera`` is a CameraSpec in the points' frame, ``depth_m`` (H, W) its depth (z along the optical axis; 0 or
    NaN for none). Each point is judged against the ``window_px`` square around its pixel, its nearest and its
    farthest depth: on a face seen at a grazing angle one pixel spans centimetres of depth.
    """

    def __init__(self, camera, depth_m: np.ndarray, tol_m: float, window_px: int = 3):
        D = np.asarray(depth_m, float)
        valid = np.isfinite(D) & (D > 0)
        self.T_world_cam = np.asarray(camera.T, float)
        self.K = camera.intrinsics
        self.tol_m = tol_m
        self.nearest = ndimage.minimum_filter(np.where(valid, D, np.inf), size=window_px)
        self.farthest = ndimage.maximum_filter(np.where(valid, D, -np.inf), size=window_px)

    def classify(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(seen past, hidden), each (N,) bool: the camera saw only surfaces more than ``tol_m`` beyond the point,
        or only surfaces more than ``tol_m`` nearer. Neither: the point lies on a seen surface, or out of view."""
        T = self.T_world_cam
        Pc = (np.asarray(points, float) - T[:3, 3]) @ T[:3, :3]  # -> camera (OpenCV axes)
        ok = Pc[:, 2] > 1e-3
        uv = np.full((len(Pc), 2), -1)
        uv[ok] = np.floor(self.K.project(Pc[ok])).astype(int)
        H, W = self.nearest.shape
        ok &= (uv[:, 0] >= 0) & (uv[:, 0] < W) & (uv[:, 1] >= 0) & (uv[:, 1] < H)
        near = np.full(len(Pc), np.inf)
        far = np.full(len(Pc), -np.inf)
        near[ok] = self.nearest[uv[ok, 1], uv[ok, 0]]
        far[ok] = self.farthest[uv[ok, 1], uv[ok, 0]]
        seen_past = ok & np.isfinite(near) & (near > Pc[:, 2] + self.tol_m)
        hidden = ok & np.isfinite(far) & (far < Pc[:, 2] - self.tol_m)
        return seen_past, hidden


def carve_columns(
    columns_xy: np.ndarray, top_m: np.ndarray, view: DepthView, T_world_obj: np.ndarray, step_m: float, floor_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Lower each column (object frame: xy (M, 2), from z = 0 to ``top_m`` (M,)) to its highest level the camera
    did not see past; returns (the new tops, whether the column's top part lies hidden behind a nearer surface).
    A column seen past all the way down to ``floor_m`` (below it the points were cut as table) gets height 0."""
    new = np.zeros(len(columns_xy))
    hidden_top = np.zeros(len(columns_xy), bool)
    todo = np.ones(len(columns_xy), bool)
    z = np.asarray(top_m, float).copy()
    while todo.any():
        idx = np.flatnonzero(todo)
        pts = np.column_stack([columns_xy[idx], z[idx]])
        past, hidden = view.classify(geo.transform_points(T_world_obj, pts))
        done = ~past
        new[idx[done]] = z[idx[done]]
        hidden_top[idx[done]] = hidden[done]
        todo[idx[done]] = False
        z[idx[~done]] -= step_m
        gone = idx[~done][z[idx[~done]] < floor_m]
        todo[gone] = False
    return new, hidden_top


def mirrored_heightfield_mesh(
    points_obj: np.ndarray, view: DepthView, T_world_obj: np.ndarray, cell_m: float = 0.003, floor_m: float = 0.0
):
    """A closed, possibly concave solid (trimesh, object frame) from the visible points (N, 3) of one object in a
    gravity-aligned frame (``T_world_obj``) whose z = 0 is the support and whose origin's vertical is the centre to
    mirror about; ``view`` is the depth image the points came from and ``floor_m`` the lowest height points were
    kept at (lower ones were taken for the support).

    Cells with points keep their observed top, and one-cell notches between them (sparse sampling on steep faces)
    their nearest neighbour's. An empty cell takes the top of the points mirrored about the vertical plane through
    the origin that faces the camera, but only where that top lies hidden from the camera behind a nearer surface
    (otherwise the camera would have seen it). Every column is then lowered until the camera did not see past its
    top (a smear of mixed depth in front of a wall, a mirrored part that is not there), holes are filled from their
    nearest cell, and the largest connected region is kept.
    """
    P = np.asarray(points_obj, float)
    L, z = P[:, :2], np.maximum(P[:, 2], 0.0)
    cam_obj = geo.transform_points(geo.invert_transform(T_world_obj), view.T_world_cam[:3, 3][None])[0]
    n = -cam_obj[:2]  # horizontal view direction, into the object
    n /= max(float(np.linalg.norm(n)), 1e-9)
    M = L - 2 * (L @ n)[:, None] * n
    allL = np.vstack([L, M])
    origin = allL.min(0) - cell_m
    shape = tuple(int(v) for v in np.ceil((allL.max(0) + cell_m - origin) / cell_m))
    H = nan_median3(_cell_heights(L, z, origin, cell_m, shape))  # type: ignore[arg-type]
    Hm = nan_median3(_cell_heights(M, z, origin, cell_m, shape))  # type: ignore[arg-type]
    seen = np.isfinite(H)
    notch = ndimage.binary_closing(seen, structure=np.ones((3, 3)), border_value=0) & ~seen
    if notch.any():
        near = ndimage.distance_transform_edt(~seen, return_distances=False, return_indices=True)
        H[notch] = H[near[0][notch], near[1][notch]]
    mirrored = ~np.isfinite(H) & np.isfinite(Hm)
    H[mirrored] = Hm[mirrored]
    ci, cj = np.nonzero(np.isfinite(H))
    xy = origin + cell_m * (np.column_stack([ci, cj]) + 0.5)
    top, hidden = carve_columns(xy, H[ci, cj], view, T_world_obj, cell_m, floor_m)
    keep = (top >= floor_m) & (hidden | ~mirrored[ci, cj])
    H[:] = np.nan
    H[ci[keep], cj[keep]] = top[keep]
    occ = np.isfinite(H)
    lab, nlab = ndimage.label(occ, structure=np.ones((3, 3)))
    if nlab > 1:
        sizes = ndimage.sum(occ, lab, index=np.arange(1, nlab + 1))
        occ = lab == 1 + int(np.argmax(sizes))
    holes = ndimage.binary_fill_holes(occ) & ~occ
    if holes.any():
        near = ndimage.distance_transform_edt(~occ, return_distances=False, return_indices=True)
        H[holes] = H[near[0][holes], near[1][holes]]
        occ |= holes
    H[~occ] = np.nan
    return heightfield_mesh(H, cell_m, origin)


def nan_median3(H: np.ndarray) -> np.ndarray:
    """The 3x3 median of a height map over its occupied (finite) cells, empty cells left empty: depth noise off the
    top, steps kept (a bumpy top would cost the convex decomposition many more pieces)."""
    pad = np.pad(np.asarray(H, float), 1, constant_values=np.nan)
    nx, ny = H.shape
    stack = np.stack([pad[i : i + nx, j : j + ny] for i in range(3) for j in range(3)])
    with warnings.catch_warnings():  # an empty cell with no occupied neighbour has no median, and needs none
        warnings.simplefilter("ignore", RuntimeWarning)
        out = np.nanmedian(stack, axis=0)
    return np.where(np.isfinite(H), out, np.nan)


def surface_distances_m(mesh, points: np.ndarray, samples: int = 20000) -> np.ndarray:
    """Distance (N,) of each point to the mesh's surface, approximated by its nearest of ``samples`` points spread
    evenly over the surface (a few tenths of a millimetre too long on a 10 cm object)."""
    import trimesh

    S, _ = trimesh.sample.sample_surface(mesh, samples, seed=0)
    return cKDTree(S).query(np.asarray(points, float))[0]


def convex_pieces(mesh, threshold: float = 0.05, max_pieces: int = 16) -> tuple[tuple, str]:
    """Convex pieces (trimesh hulls) of a closed mesh for MuJoCo's collision, and a note on how they were made.

    A mesh that fills 95 % of its hull is its hull. Otherwise CoACD (``simpact[geometry]``) decomposes it; without
    CoACD the convex hull stands in, and the note says so.
    """
    import trimesh

    hull = mesh.convex_hull
    if abs(mesh.volume) >= 0.95 * hull.volume:
        return (hull,), "convex"
    try:
        import coacd
    except ImportError:
        log.warning("CoACD is not installed: a concave completed shape collides as its convex hull")
        return (hull,), "convex hull: CoACD missing, pip install 'simpact[geometry]'"
    coacd.set_log_level("error")
    # A shallower search than CoACD's default: 4 times faster on an L-shaped bracket, with the same two pieces.
    parts = coacd.run_coacd(
        coacd.Mesh(np.asarray(mesh.vertices), np.asarray(mesh.faces)),
        threshold=threshold,
        max_convex_hull=max_pieces,
        resolution=1000,
        mcts_iterations=60,
        mcts_max_depth=2,
        mcts_nodes=10,
        seed=0,
    )
    pieces = tuple(trimesh.Trimesh(v, f).convex_hull for v, f in parts)
    return pieces, f"{len(pieces)} convex pieces (CoACD)"


def free_space_violation(mesh_world, view: DepthView, samples: int = 4000) -> float:
    """The fraction of a candidate surface facing the camera (within 75 degrees of head-on; at grazing angles a
    sample's pixel shows what lies beyond the edge) and not hidden behind a nearer surface that the camera saw past:
    space the candidate fills that was seen empty. 0 when no sample can be judged."""
    import trimesh

    S, face = trimesh.sample.sample_surface(mesh_world, samples, seed=0)
    N = np.asarray(mesh_world.face_normals)[face]
    ray = view.T_world_cam[:3, 3] - S
    facing = np.einsum("ij,ij->i", N, ray) > np.cos(np.radians(75)) * np.linalg.norm(ray, axis=1)
    past, hidden = view.classify(S[facing])
    judged = int(np.sum(~hidden))
    return float(past.sum() / judged) if judged else 0.0
