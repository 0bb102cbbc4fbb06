"""Shape measures of particle sets (dough, beans), shared by the lab's success checks and the offline judge.

Definitions are in docs/measures_particles.md. Units: metres; the table is the plane z = 0.
"""

from __future__ import annotations

import math

import numpy as np

DOUGH_SUCCESS_RATIO = 1.5  # the paper: the dough's two sides within a ratio of 1.5


def _hull_2d(P: np.ndarray) -> np.ndarray:
    """Convex hull vertices (counter-clockwise) of 2-D points by the monotone chain."""
    pts = np.unique(P, axis=0)
    if len(pts) < 3:
        return pts

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list = []
    for p in pts[::-1]:
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


def _polygon_area(H: np.ndarray) -> float:
    x, y = H[:, 0], H[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def dough_side_ratio(points_m: np.ndarray) -> dict:
    """Sides of the dough's footprint and their ratio.

    The particles are projected on the table (xy); the minimum-area rectangle enclosing the convex hull of
    the footprint (rotating calipers: one side lies on a hull edge) gives sides ``a >= b``. Returns
    ``{"a_m", "b_m", "ratio" (a / b), "yaw_rad" (direction of side a), "rectangularity" (hull area /
    rectangle area, 1 for a perfect rectangle, pi/4 for a disc), "success" (ratio <= 1.5)}``.
    """
    P = np.asarray(points_m, float)[:, :2]
    H = _hull_2d(P)
    if len(H) < 3:
        raise ValueError("dough_side_ratio needs at least 3 non-collinear points")
    best: tuple[float, float, float, np.ndarray] | None = None
    for i in range(len(H)):
        e = H[(i + 1) % len(H)] - H[i]
        n = np.linalg.norm(e)
        if n < 1e-12:
            continue
        u = e / n
        v = np.array([-u[1], u[0]])
        pu, pv = H @ u, H @ v
        su, sv = pu.max() - pu.min(), pv.max() - pv.min()
        area = su * sv
        if best is None or area < best[0]:
            best = (area, su, sv, u)
    assert best is not None  # a hull of 3 or more points has a non-degenerate edge
    area, su, sv, u = best
    a, b = max(su, sv), min(su, sv)
    dir_a = u if su >= sv else np.array([-u[1], u[0]])
    yaw = math.atan2(dir_a[1], dir_a[0])
    yaw = (yaw + math.pi / 2) % math.pi - math.pi / 2  # a side's direction is defined modulo pi
    ratio = a / b if b > 0 else math.inf
    return {
        "a_m": float(a),
        "b_m": float(b),
        "ratio": float(ratio),
        "yaw_rad": float(yaw),
        "rectangularity": float(_polygon_area(H) / area) if area > 0 else 0.0,
        "success": bool(ratio <= DOUGH_SUCCESS_RATIO),
    }


def fraction_inside_box(
    points_m: np.ndarray,
    box_center_xy,
    box_size_xy,
    yaw: float,
    z_top: float,
    wall_thickness_m: float = 0.0,
    z_margin_m: float = 0.01,
) -> float:
    """Fraction of particles inside a box's inner footprint.

    A particle counts when its xy, in the box frame (centre ``box_center_xy``, turned by ``yaw`` rad about
    z), lies within the outer size ``box_size_xy`` minus the walls (``wall_thickness_m`` each side), and its
    height is at most ``z_top + z_margin_m`` (a bean held above the box is not in it).
    """
    P = np.asarray(points_m, float)
    if len(P) == 0:
        return 0.0
    c, s = math.cos(yaw), math.sin(yaw)
    d = P[:, :2] - np.asarray(box_center_xy, float)
    lx = c * d[:, 0] + s * d[:, 1]
    ly = -s * d[:, 0] + c * d[:, 1]
    hx = box_size_xy[0] / 2 - wall_thickness_m
    hy = box_size_xy[1] / 2 - wall_thickness_m
    inside = (np.abs(lx) <= hx) & (np.abs(ly) <= hy) & (P[:, 2] <= z_top + z_margin_m)
    return float(np.count_nonzero(inside) / len(P))
