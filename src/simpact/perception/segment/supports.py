"""Supports: the surface each cluster rests on (a bin's floor, a shelf), and an open container's parts at table
level."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.spatial import cKDTree

from simpact.core.observation import Observation
from simpact.perception.segment.clusters import Cluster, SegmenterConfig, min_area_rectangle
from simpact.perception.segment.colour import MIN_HUE_CHROMA, hue_difference_deg, rgb_to_lab
from simpact.perception.segment.plane import Plane


def support_level(
    xy_obj: np.ndarray,
    base_m: float,
    xy_all: np.ndarray,
    h_all: np.ndarray,
    own: np.ndarray,
    cfg: SegmenterConfig,
    noise_m: float = 0.0,
) -> tuple[float, np.ndarray]:
    """The height above the table (m) of the surface an object rests on, and the indices (into ``xy_all``) of the
    points on that surface; 0.0 and none for the table itself.

    ``xy_obj`` (M, 2) is the object's footprint points, ``base_m`` its lowest visible height above the table,
    ``xy_all`` (N, 2) and ``h_all`` (N,) all other points that may support it (``own`` (N,) bool marks the object's
    own, left out). An object seen down to the clusters' cut (``above_table_m``) stands on the table. Otherwise the
    support is the highest horizontal surface, no higher than the base, within ``support_reach_m`` of the
    footprint: a peak of the heights' histogram (walls spread over many bins, a floor fills one), so a bin's or
    tray's floor, a raised part of the table, or the top of what it is stacked on.
    """
    bw = max(0.003, 2.0 * noise_m)
    if base_m <= cfg.above_table_m + bw or len(xy_obj) == 0:
        return 0.0, np.zeros(0, np.int64)
    r = cfg.support_reach_m
    lo, hi = xy_obj.min(0) - r, xy_obj.max(0) + r
    cand = np.all((xy_all >= lo) & (xy_all <= hi), axis=1) & ~own & (h_all <= base_m + bw) & (h_all > -bw)
    ci = np.flatnonzero(cand)
    if len(ci) < cfg.support_min_points:
        return 0.0, np.zeros(0, np.int64)
    src = xy_obj if len(xy_obj) <= 3000 else xy_obj[np.random.default_rng(0).choice(len(xy_obj), 3000, replace=False)]
    d = cKDTree(src).query(xy_all[ci], distance_upper_bound=r)[0]
    ci = ci[np.isfinite(d)]
    if len(ci) < cfg.support_min_points:
        return 0.0, np.zeros(0, np.int64)
    hc = h_all[ci]
    edges = np.arange(-bw, base_m + 2 * bw, bw)
    count = np.histogram(hc, edges)[0]
    for k in range(len(count) - 1, -1, -1):
        if (
            count[k] < cfg.support_min_points
            or count[k] < count[max(k - 1, 0)]
            or (k + 1 < len(count) and count[k] < count[k + 1])
        ):
            continue  # too few, or the shoulder of a level just beside it
        ring = np.r_[count[max(0, k - 7) : max(0, k - 1)], count[k + 2 : k + 8]]
        if len(ring) and count[k] < 3.0 * max(float(np.median(ring)), 1.0):
            continue  # part of a slope or a wall, not a level
        sel = np.abs(hc - (edges[k] + edges[k + 1]) / 2) <= bw
        Q = np.column_stack([xy_all[ci[sel]], hc[sel]])
        normal = np.linalg.eigh(np.cov((Q - Q.mean(0)).T))[1][:, 0]
        if abs(normal[2]) < np.cos(np.radians(35.0)):
            continue  # a band of a vertical face (an object's foot in another colour), not a floor
        level = float(np.median(hc[sel]))
        if level <= cfg.above_table_m:
            return 0.0, np.zeros(0, np.int64)
        return level, ci[sel]
    return 0.0, np.zeros(0, np.int64)


def mask_support(
    obs: Observation, plane: Plane, mask: np.ndarray, cfg: SegmenterConfig, exclude_pixels: np.ndarray | None = None
) -> tuple[float, np.ndarray]:
    """:func:`support_level` of a segment given as an image mask (H, W) (any segmenter's): the height above the
    table of the surface it rests on, and the flat pixel indices of that surface (none for the table). The robot's
    own pixels (``exclude_pixels``: ``TableScene.robot_pixels``) never support anything."""
    P = obs.points_world().reshape(-1, 3)
    ok = np.isfinite(P[:, 2])
    own = mask.ravel() & ok
    if exclude_pixels is not None and len(exclude_pixels):
        ok[exclude_pixels] = False
    ok |= own
    idx = np.flatnonzero(ok)
    h = plane.height(P[idx])
    mine = own[idx]
    if not mine.any():
        return 0.0, np.zeros(0, np.int64)
    hm = h[mine]
    hm = hm[hm > cfg.above_table_m]
    if len(hm) == 0:
        return 0.0, np.zeros(0, np.int64)
    level, at = support_level(
        P[idx][mine & (h > cfg.above_table_m), :2],
        float(np.percentile(hm, 2)),
        P[idx, :2],
        h,
        mine,
        cfg,
        plane.residual_m,
    )
    return level, idx[at]


def free_below(
    obs: Observation, low_points: np.ndarray, drops_m: Sequence[float], margin_m: float = 0.005, min_known: int = 5
) -> float | None:
    """Fraction of the space ``drops_m`` below ``low_points`` (N, 3), an object's lowest visible points, that the
    camera sees through (its ray ends farther away): near 1 for a thing hanging in the air, near 0 for one whose
    underside is hidden by its support or an occluder, or that stands on another object whose side goes on below
    it (the ray ends there, within ``margin_m``). None when too little of it is in view."""
    if len(low_points) == 0 or len(drops_m) == 0:
        return None
    S = np.vstack([np.asarray(low_points, float) - np.array([0.0, 0.0, d]) for d in drops_m])
    T = obs.camera.T
    Pc = (S - T[:3, 3]) @ T[:3, :3]
    ok = Pc[:, 2] > 0.05
    uv = obs.camera.intrinsics.project(Pc[ok])
    H, W = obs.depth_m.shape
    col, row = np.floor(uv[:, 0]).astype(int), np.floor(uv[:, 1]).astype(int)
    inside = (col >= 0) & (col < W) & (row >= 0) & (row < H)
    z = Pc[ok][inside, 2]
    D = obs.depth_m[row[inside], col[inside]]
    known = np.isfinite(D)
    free = known & (D > z + margin_m)
    blocked = known & ~free
    if known.sum() < min_known:
        return None
    return float(free.sum() / (free.sum() + blocked.sum()))


def container_low_pixels(
    obs: Observation, plane: Plane, container: Sequence[Cluster], cfg: SegmenterConfig, margin_m: float = 0.01
) -> np.ndarray:
    """Flat pixel indices of an open container's parts at table level: its floor and a ramp, thinner than the
    ``above_table_m`` that keeps depth noise out of the clusters, found by colour instead of height.

    The pixels lie within ``plane_threshold_m`` below to ``above_table_m`` above the table, inside the
    minimum-area rectangle of the container's clusters (its walls, wings) grown by ``margin_m``, and share its hue
    (within ``container_low_hue_deg``; the table's own colour differs). A greyish container has no usable hue and
    gets none.
    """
    pts = np.vstack([c.points_world for c in container])
    lab_ref = np.median(np.vstack([c.lab for c in container]), axis=0)
    if cfg.container_low_hue_deg is None or np.hypot(*lab_ref[1:]) < MIN_HUE_CHROMA:
        return np.zeros(0, np.int64)
    centre, (a, b), theta, _ = min_area_rectangle(pts[:, :2])
    P = obs.points_world().reshape(-1, 3)
    idx = np.flatnonzero(np.isfinite(P[:, 2]))
    c, s = np.cos(theta), np.sin(theta)
    local = (P[idx, :2] - centre) @ np.array([[c, -s], [s, c]])  # into the rectangle's frame
    near = np.all(np.abs(local) <= np.array([a, b]) / 2 + margin_m, axis=1)
    idx = idx[near]
    h = plane.height(P[idx])
    idx = idx[(h > -cfg.plane_threshold_m) & (h <= cfg.above_table_m)]
    lab = rgb_to_lab(obs.rgb.reshape(-1, 3)[idx].astype(float))
    same = (np.hypot(lab[:, 1], lab[:, 2]) >= MIN_HUE_CHROMA) & (
        hue_difference_deg(lab, lab_ref) < cfg.container_low_hue_deg
    )
    return idx[same]
