"""An object's 3-D points from its mask: depth median-filtered inside the mask, and a container's floor and walls
filtered apart."""

from __future__ import annotations

import numpy as np

from simpact.core.observation import Observation
from simpact.perception.segment import Plane


def masked_median_depth(depth_m: np.ndarray, mask: np.ndarray, k: int = 5) -> np.ndarray:
    """Depth (H, W) where each masked pixel takes the median of the valid masked depths in its k x k window.

    Only the object's own pixels enter its median, so edges do not pull points towards the background; outside
    the mask the depth is unchanged. On a planar face the median of a depth ramp is unbiased.
    """
    out = np.array(depth_m, float, copy=True)
    if k < 2 or not mask.any():
        return out
    rows, cols = np.nonzero(mask)
    r0, r1, c0, c1 = rows.min(), rows.max() + 1, cols.min(), cols.max() + 1
    h = k // 2
    crop = np.where(
        mask[r0:r1, c0:c1] & np.isfinite(out[r0:r1, c0:c1]) & (out[r0:r1, c0:c1] > 0), out[r0:r1, c0:c1], np.nan
    )
    padded = np.pad(crop, h, constant_values=np.nan)
    win = np.lib.stride_tricks.sliding_window_view(padded, (2 * h + 1, 2 * h + 1))  # (h, w, k, k)
    sel = mask[r0:r1, c0:c1]
    med = np.nanmedian(win[sel].reshape(int(sel.sum()), -1), axis=1)
    block = out[r0:r1, c0:c1]
    block[sel] = np.where(np.isfinite(crop[sel]), med, block[sel])
    return out


def object_points(observation: Observation, mask: np.ndarray, median_px: int) -> np.ndarray:
    """World points (N, 3) of the valid masked pixels, the depth first median-filtered within the mask."""
    import warnings as _w

    with _w.catch_warnings():
        _w.simplefilter("ignore", RuntimeWarning)  # all-NaN windows keep their raw depth
        depth = masked_median_depth(observation.depth_m, mask, median_px)
    rows, cols = np.nonzero(mask)
    z = depth[rows, cols]
    ok = np.isfinite(z) & (z > 0)
    K = observation.camera.intrinsics
    u, v = cols[ok] + 0.5, rows[ok] + 0.5  # pixel centres, as Observation.points_world
    Pc = np.column_stack([(u - K.cx) * z[ok] / K.fx, (v - K.cy) * z[ok] / K.fy, z[ok]])
    T = observation.camera.T
    return Pc @ T[:3, :3].T + T[:3, 3]


def container_points(
    observation: Observation, mask: np.ndarray, plane: Plane, split_m: float, median_px: int
) -> np.ndarray:
    """World points (N, 3) of an open container's mask, its table-level part (at most ``split_m`` above the table
    plane: a floor, a ramp) median-filtered apart from the rest (walls, wings), so that a wall top's median does not
    take in the floor beside it."""
    P = observation.points_world().reshape(-1, 3)
    ok = np.isfinite(P[:, 2])
    low = np.zeros(len(P), bool)
    low[ok] = plane.height(P[ok]) <= split_m
    low = mask & low.reshape(mask.shape)
    return np.vstack([object_points(observation, mask & ~low, median_px), object_points(observation, low, median_px)])
