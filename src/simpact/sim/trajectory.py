"""The commanded TCP trajectory through a list of waypoints, shared by every simulator.

Between waypoints the position moves on a straight line with a smooth (minimum-jerk) time scaling, the
orientation by slerp, and the width linearly; each segment lasts its waypoint's ``duration_s``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from simpact.core import geometry as geo
from simpact.core.types import Pose, Waypoint


def _slerp(q0: np.ndarray, q1: np.ndarray, s: float) -> np.ndarray:
    d = float(np.dot(q0, q1))
    if d < 0:
        q1, d = -q1, -d
    if d > 0.9995:
        return geo.quat_normalize(q0 + s * (q1 - q0))
    th = np.arccos(d)
    return (np.sin((1 - s) * th) * q0 + np.sin(s * th) * q1) / np.sin(th)


def min_jerk(s: float) -> float:
    s = min(max(s, 0.0), 1.0)
    return s * s * s * (10 - 15 * s + 6 * s * s)


class GripperTrajectory:
    """Commanded TCP pose and width as a function of time from the start of a rollout."""

    def __init__(self, start: Pose, start_width_m: float, waypoints: Sequence[Waypoint]):
        self.positions = [start.p] + [w.pose.p for w in waypoints]  # (n+1) x (3,)
        self.quats = [start.q] + [w.pose.q for w in waypoints]
        self.widths = [float(start_width_m)] + [w.gripper_width_m for w in waypoints]
        self.end_times_s = np.cumsum([w.duration_s for w in waypoints]) if waypoints else np.zeros(0)

    @property
    def duration_s(self) -> float:
        return float(self.end_times_s[-1]) if len(self.end_times_s) else 0.0

    def segment(self, t_s: float) -> tuple[int, float]:
        """Index of the waypoint being approached at time ``t_s`` and the phase in [0, 1]."""
        if not len(self.end_times_s):
            return 0, 1.0
        i = int(np.searchsorted(self.end_times_s, t_s, side="left"))
        if i >= len(self.end_times_s):
            return len(self.end_times_s) - 1, 1.0
        t0 = self.end_times_s[i - 1] if i > 0 else 0.0
        return i, (t_s - t0) / (self.end_times_s[i] - t0)

    def sample(self, t_s: float) -> tuple[np.ndarray, np.ndarray, float]:
        """(position (3,), quaternion (w, x, y, z), width) commanded at time ``t_s``."""
        if not len(self.end_times_s):
            return self.positions[0].copy(), self.quats[0].copy(), self.widths[0]
        i, s = self.segment(t_s)
        sm = min_jerk(s)
        p = self.positions[i] + sm * (self.positions[i + 1] - self.positions[i])
        q = _slerp(self.quats[i], self.quats[i + 1], sm)
        w = self.widths[i] + min(max(s, 0.0), 1.0) * (self.widths[i + 1] - self.widths[i])
        return p, q, w


def sample_many(traj: GripperTrajectory, times_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vectorized :meth:`GripperTrajectory.sample` at many times: positions (T, 3), quats (T, 4), widths (T,)."""
    t = np.asarray(times_s, float)
    n = len(traj.end_times_s)
    if n == 0:
        return (
            np.repeat(traj.positions[0][None], len(t), 0),
            np.repeat(traj.quats[0][None], len(t), 0),
            np.full(len(t), traj.widths[0]),
        )
    i = np.minimum(np.searchsorted(traj.end_times_s, t, side="left"), n - 1)
    t0 = np.where(i > 0, traj.end_times_s[np.maximum(i - 1, 0)], 0.0)
    s = np.clip((t - t0) / (traj.end_times_s[i] - t0), 0.0, 1.0)
    sm = s**3 * (10 - 15 * s + 6 * s * s)
    P0, P1 = np.array(traj.positions)[i], np.array(traj.positions)[i + 1]
    W0, W1 = np.array(traj.widths)[i], np.array(traj.widths)[i + 1]
    Q0, Q1 = np.array(traj.quats)[i], np.array(traj.quats)[i + 1]
    d = np.sum(Q0 * Q1, axis=1)
    Q1 = np.where(d[:, None] < 0, -Q1, Q1)
    d = np.abs(d)
    th = np.arccos(np.clip(d, -1.0, 1.0))
    small = th < 1e-4
    sin_th = np.where(small, 1.0, np.sin(th))
    a = np.where(small, 1 - sm, np.sin((1 - sm) * th) / sin_th)
    b = np.where(small, sm, np.sin(sm * th) / sin_th)
    Q = a[:, None] * Q0 + b[:, None] * Q1
    Q /= np.linalg.norm(Q, axis=1, keepdims=True)
    return P0 + sm[:, None] * (P1 - P0), Q, W0 + s * (W1 - W0)
