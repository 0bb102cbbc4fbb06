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
