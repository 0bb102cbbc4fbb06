"""Distances between two shapes given as points (metres): arc-length-matched polylines and point clouds."""

from __future__ import annotations

import numpy as np


def resample_polyline(P: np.ndarray, n: int = 50) -> np.ndarray:
    """``n`` points evenly spaced by arc length along the polyline ``P`` (N, D)."""
    P = np.asarray(P, float)
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))]
    t = np.linspace(0.0, s[-1], n)
    return np.column_stack([np.interp(t, s, P[:, k]) for k in range(P.shape[1])])


def centerline_distance_m(a: np.ndarray, b: np.ndarray, n: int = 50) -> float:
    """Mean distance of arc-length-matched points of two polylines, ``b`` taken in the direction that matches."""
    a, b = resample_polyline(a, n), resample_polyline(b, n)
    d = np.linalg.norm(a - b, axis=1).mean()
    return float(min(d, np.linalg.norm(a - b[::-1], axis=1).mean()))


def chamfer_distance_m(a: np.ndarray, b: np.ndarray, max_points: int | None = None) -> float:
    """Symmetric mean Chamfer distance: the mean nearest-neighbour distance from a to b and from b to a, halved;
    ``max_points`` thins each cloud by striding first (for a distance taken on every replan)."""
    from scipy.spatial import cKDTree

    a, b = np.asarray(a, float), np.asarray(b, float)
    if max_points:
        a, b = a[:: max(1, len(a) // max_points)], b[:: max(1, len(b) // max_points)]
    return float(0.5 * (cKDTree(b).query(a)[0].mean() + cKDTree(a).query(b)[0].mean()))
