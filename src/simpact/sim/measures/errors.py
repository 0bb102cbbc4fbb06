"""Errors between two estimates of one scene, such as a simulated final state and the world's after execution:
named objects paired by where they stand, their position errors, and a dough footprint's side error.

Names are never compared across the two: perception names objects its own way, so pairs come from positions.
Units: metres; both estimates in one frame.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike

from simpact.sim.measures.particles import dough_side_ratio

MATCH_MAX_M = 0.05  # an object further than this (xy) from every object of the other set is matched to none


def match_objects(
    a: Mapping[str, Sequence[float]], b: Mapping[str, Sequence[float]], max_distance_m: float = MATCH_MAX_M
) -> dict[str, str]:
    """Name in ``a`` -> name in ``b``, pairing positions (compared in xy) greedily by increasing distance, each
    name used once, pairs further apart than ``max_distance_m`` left out."""
    pairs = sorted(
        (float(np.linalg.norm(np.asarray(p, float)[:2] - np.asarray(q, float)[:2])), na, nb)
        for na, p in a.items()
        for nb, q in b.items()
    )
    out: dict[str, str] = {}
    used: set[str] = set()
    for dist, na, nb in pairs:
        if dist > max_distance_m or na in out or nb in used:
            continue
        out[na] = nb
        used.add(nb)
    return out


def position_errors_m(a: Mapping[str, ArrayLike], b: Mapping[str, ArrayLike]) -> dict[str, float]:
    """Name -> distance between its position in ``a`` and in ``b`` (3-D), for the names both hold."""
    return {n: float(np.linalg.norm(np.asarray(p, float) - np.asarray(b[n], float))) for n, p in a.items() if n in b}


def footprint_side_error_m(a: np.ndarray, b: np.ndarray) -> float:
    """Mean absolute difference of the two footprint sides (``dough_side_ratio``'s minimum-area rectangle, the
    shape_dough check's own measure) of two point sets (N, 3)."""
    ra, rb = dough_side_ratio(a), dough_side_ratio(b)
    return float(0.5 * (abs(ra["a_m"] - rb["a_m"]) + abs(ra["b_m"] - rb["b_m"])))
