"""The table plane: RANSAC on a subset, refit by SVD on the inliers."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from simpact.errors import PerceptionError


# --- table plane ------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Plane:
    """The plane n . x = d in the world frame (unit normal pointing up, towards the camera side)."""

    normal: np.ndarray  # (3,)
    offset_m: float
    inlier_fraction: float
    residual_m: float = 0.0  # robust spread (1.4826 MAD) of the inliers' distances: the depth noise on the table

    def height(self, points: np.ndarray) -> np.ndarray:
        """Signed distance of points (..., 3) above the plane, metres."""
        return points @ self.normal - self.offset_m

    @property
    def tilt_deg(self) -> float:
        return float(np.degrees(np.arccos(np.clip(abs(self.normal[2]), -1, 1))))

    def z_at(self, xy: np.ndarray) -> np.ndarray:
        n = self.normal
        return (self.offset_m - xy[..., 0] * n[0] - xy[..., 1] * n[1]) / n[2]


_Z_UP = np.array([0.0, 0.0, 1.0])


def _svd_plane(P: np.ndarray, up: np.ndarray = _Z_UP) -> tuple[np.ndarray, float]:
    c = P.mean(0)
    Q = P - c
    n = np.linalg.eigh(Q.T @ Q)[1][:, 0]  # smallest-eigenvalue direction: the SVD's last row, 50x cheaper
    if n @ up < 0:
        n = -n
    return n, float(n @ c)


def fit_table_plane(
    points_world: np.ndarray,
    threshold_m: float = 0.005,
    iterations: int = 200,
    subset: int = 5000,
    max_tilt_deg: float = 30.0,
    seed: int = 0,
    up: np.ndarray = _Z_UP,
    min_band_m: float = 0.001,
) -> tuple[Plane, np.ndarray]:
    """RANSAC for the dominant plane among points (N, 3) whose normal is within ``max_tilt_deg`` of ``up`` (the
    world's z by default; the world's up expressed in the points' own frame otherwise, e.g. a camera's).

    Hypotheses are scored on a random subset of ``subset`` points (scoring all 250k costs seconds), the best is
    refit by SVD on all its inliers (twice). Where the depth is much cleaner than the threshold (four robust
    sigmas of the inliers' distances, at least ``min_band_m``, below it) the refit uses that narrower band, so that
    things lying within the threshold of the table do not tilt it. Returns the plane and the inlier mask (N,).
    """
    P = np.asarray(points_world, float)
    if len(P) < 3:
        raise PerceptionError("too few valid depth points to find the table plane: check the depth image")
    rng = np.random.default_rng(seed)
    S = P[rng.choice(len(P), size=min(subset, len(P)), replace=False)]
    tri = S[rng.integers(0, len(S), size=(iterations, 3))]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(n, axis=1)
    ok = norm > 1e-9
    n[ok] /= norm[ok, None]
    up = np.asarray(up, float)
    n[n @ up < 0] *= -1
    ok &= n @ up > np.cos(np.radians(max_tilt_deg))  # the table is near-horizontal in the world frame
    if not ok.any():
        raise PerceptionError("no horizontal plane found in the depth: check T_world_cam (is z up?)")
    n, tri = n[ok], tri[ok]
    d = np.einsum("ij,ij->i", n, tri[:, 0])
    score = (np.abs(S @ n.T - d) < threshold_m).sum(0)
    best = int(np.argmax(score))
    normal, off = n[best], float(d[best])
    for _ in range(2):
        inl = np.abs(P @ normal - off) < threshold_m
        normal, off = _svd_plane(P[inl], up)
    r = P @ normal - off
    inl = np.abs(r) < threshold_m
    sigma = 1.4826 * float(np.median(np.abs(r[inl])))
    band = max(4.0 * sigma, min_band_m)
    if band < threshold_m:
        # Clean depth (a rendered or a very good sensor): the threshold's band takes in what lies on the table
        # (a robot's base plate, a rim's foot) and tilts the refit; refit on the table's own spread instead.
        for _ in range(2):
            normal, off = _svd_plane(P[np.abs(P @ normal - off) < band], up)
        r = P @ normal - off
        sigma = 1.4826 * float(np.median(np.abs(r[np.abs(r) < band])))
        inl = np.abs(r) < threshold_m
    return Plane(normal=normal, offset_m=off, inlier_fraction=float(inl.mean()), residual_m=sigma), inl
