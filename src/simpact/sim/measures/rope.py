"""Rope shape measures shared by the lab's shape_rope success check and the planner's offline judge.

Opening ratio (the paper's shape_rope criterion, success when it lies in [0.5, 2.0]); everything is
measured on the ordered centreline projected onto the table (x, y in metres):

- ends ``e0``, ``e1``: the first and last centreline points; opening width ``w = |e1 - e0|``;
- the chord: the line through ``e0`` and ``e1``; each point's signed perpendicular distance to it;
- the rope's side: the side of the chord holding most of the rope (the larger sum of distances on
  either side); depth ``d``: the largest perpendicular distance to the chord among the points on that
  side;
- ratio ``w / d``: inf when ``d`` is (nearly) zero (a straight rope) and 0 when both ends coincide
  (a hairpin folded shut). A U is wide open (ratio near 1); a flat arc is shallow (large ratio); a
  hairpin is deep and narrow (small ratio).

``same_side`` says whether the whole rope lies on one side of the chord (within a tolerance): an S shape
crosses it, a U does not. When the ends coincide the chord is undefined; then the depth is measured as
the largest distance from the ends' midpoint.
"""

from __future__ import annotations

import numpy as np

from simpact.errors import ConfigError

U_RATIO_RANGE = (0.5, 2.0)  # the paper's success range for shape_rope


def _xy(centerline_m) -> np.ndarray:
    P = np.asarray(centerline_m, float)
    if P.ndim != 2 or P.shape[1] not in (2, 3) or len(P) < 2:
        raise ConfigError(f"a rope centreline must be an ordered (N, 2) or (N, 3) array with N >= 2, got {P.shape}")
    return P[:, :2]


def rope_metrics(centerline_m, side_tolerance_m: float = 0.005, straight_tolerance_m: float = 1e-4) -> dict:
    """Opening width, depth and ratio of an ordered rope centreline (N, 2|3), world metres.

    Returns ``ratio``, ``width_m``, ``depth_m``, ``length_m`` (3D polyline length when z is given),
    ``end0_m``, ``end1_m`` (xy), ``same_side`` (no point farther than ``side_tolerance_m`` on the other side
    of the chord) and ``is_u`` (ratio in [0.5, 2.0] and same side).
    """
    P3 = np.asarray(centerline_m, float)
    P = _xy(P3)
    e0, e1 = P[0], P[-1]
    chord = e1 - e0
    w = float(np.linalg.norm(chord))
    if w < 1e-9:
        dist = np.linalg.norm(P - 0.5 * (e0 + e1), axis=1)
        d = float(dist.max())
        same_side = True
    else:
        nrm = np.array([-chord[1], chord[0]]) / w
        s = (P - e0) @ nrm  # signed perpendicular distances
        side = 1.0 if s[s > 0].sum() >= -s[s < 0].sum() else -1.0
        s = side * s
        d = float(max(s.max(), 0.0))
        same_side = bool(s.min() >= -side_tolerance_m)
    if d <= straight_tolerance_m:
        ratio = float("inf")
    else:
        ratio = w / d
    lo, hi = U_RATIO_RANGE
    return {
        "ratio": ratio,
        "width_m": w,
        "depth_m": d,
        "length_m": float(np.sum(np.linalg.norm(np.diff(P3, axis=0), axis=1))),
        "end0_m": [float(v) for v in e0],
        "end1_m": [float(v) for v in e1],
        "same_side": same_side,
        "is_u": bool(lo <= ratio <= hi and same_side),
    }


def rope_opening_ratio(centerline_m) -> float:
    """Opening width over depth of an ordered centreline (N, 2|3); see the module docstring."""
    return rope_metrics(centerline_m)["ratio"]


def is_u_shape(centerline_m, ratio_range: tuple[float, float] = U_RATIO_RANGE) -> bool:
    """The paper's shape_rope success: opening ratio within ``ratio_range`` and the rope on one side."""
    m = rope_metrics(centerline_m)
    return bool(ratio_range[0] <= m["ratio"] <= ratio_range[1] and m["same_side"])
