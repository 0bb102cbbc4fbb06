"""What the rope touches besides itself: rigid objects resting on it, box obstacles and the gripper's jaws.

Rigid objects are static for the rope solver. One resting on rope particles (its footprint over particles at
table level) presses them with its weight and grips them with its underside (docs/rope.md, "Held under an
object"); a box pushes particles out of itself along its SDF normal, and so do the jaws. Frames: world, z up,
table top z = 0; quaternions (w, x, y, z).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from simpact.core import geometry as geo
from simpact.sim.gripper_geometry import JAWS, OrientedBox, box_sdf
from simpact.sim.rope.model import RopeModel

TOUCH_TOL_M = 1e-4  # a particle this close above the table (centre at radius + this) touches it


def grasp_region(points_m, tcp_pos_m, tcp_quat_wxyz, width_m: float, radius_m, tool: str = "fingers") -> np.ndarray:
    """(N,) bool: points (N, 3) whose sphere lies between the jaws of an opening ``width_m``.

    Between means: within the inner gap along the gripper's y axis, within the jaw's x extent and along
    the jaw's z extent (each widened by the radius). Both the rope solver and the MuJoCo benchmark grasp
    the particles this selects when the jaws close.
    """
    jaw = JAWS[tool]
    R = geo.quat_to_matrix(np.asarray(tcp_quat_wxyz, float))
    local = (np.asarray(points_m, float) - np.asarray(tcp_pos_m, float)) @ R  # (N, 3) in the TCP frame
    r = np.broadcast_to(np.asarray(radius_m, float), (len(local),))
    hx, _, hz = jaw.half_extents_m
    return (
        (np.abs(local[:, 0]) <= hx + r)
        & (np.abs(local[:, 1]) <= width_m / 2 + r)
        & (local[:, 2] >= jaw.z_center_m - hz - r)
        & (local[:, 2] <= jaw.z_center_m + hz + r)
    )


def jaw_candidates(
    x_m: np.ndarray,
    tcp_pos_m: np.ndarray,
    R_world_tcp: np.ndarray,
    width_m: float,
    free: np.ndarray,
    radius_m: np.ndarray,
    tool: str,
) -> np.ndarray | None:
    """(N,) mask of free particles inside the jaws' bounding region (TCP frame), or None if there are none."""
    jaw = JAWS[tool]
    hx, hy, hz = jaw.half_extents_m
    local = (x_m - tcp_pos_m) @ R_world_tcp
    r = radius_m
    near = (
        free
        & (np.abs(local[:, 0]) < hx + r)
        & (np.abs(local[:, 1]) < width_m / 2 + 2 * hy + r)
        & (np.abs(local[:, 2] - jaw.z_center_m) < hz + r)
    )
    return near if near.any() else None


def clamped_particles(x_m: np.ndarray, radius_m: np.ndarray, objects) -> np.ndarray:
    """(N,) bool: rope particles that some rigid object in ``objects`` rests on (see ``particles_under``)."""
    out = np.zeros(len(x_m), bool)
    for o in objects:
        out |= particles_under(x_m, radius_m, o)
    return out


def particles_under(x_m: np.ndarray, radius_m: np.ndarray, obj) -> np.ndarray:
    """(N,) bool: rope particles (N, 3) that the rigid object ``obj`` rests on.

    A particle is under the object when its centre lies inside the object's footprint (its upright bounding box in
    the object frame, xy) and less than its diameter above the object's bottom (a perceived rope floats a little
    above its radius): the rope runs under the object, which rests on it (the rope solver keeps rigid objects
    static). Such an object does not push rope particles at table level out of its box (the rope passes beneath
    it), only higher ones.
    """
    R = geo.quat_to_matrix(obj.pose.q)
    local = (x_m - obj.pose.p) @ R  # object frame
    half = np.array(obj.size_m) / 2
    bottom = float(obj.pose.p[2] - np.abs(R[2]) @ half)  # lowest point of the bounding box, world z
    return (np.abs(local[:, 0]) <= half[0]) & (np.abs(local[:, 1]) <= half[1]) & (x_m[:, 2] <= bottom + 2 * radius_m)


@dataclass(frozen=True, eq=False)
class Holder:
    """A rigid object resting on rope particles: it presses them with its weight and grips them with its underside."""

    obstacle: int  # the object's index in the scene
    center_m: np.ndarray  # (3,)
    R_world_obj: np.ndarray  # (3, 3)
    half_m: np.ndarray  # (3,) half extents of its bounding box
    bottom_z_m: float
    weight_n: float  # its weight along the table normal, N
    threaded_idx: np.ndarray  # (T,) the particles the rope runs under it with, at the start
    mu_top: np.ndarray  # (N,) rope-object friction: the lower of the two coefficients (docs/contacts.md)


def holders(model: RopeModel, objects, gravity_m_s2: np.ndarray) -> list[Holder]:
    """The rigid objects among ``objects`` that rest on some of the rope's initial particles."""
    out = []
    for i, o in enumerate(objects):
        threaded = particles_under(model.x0_m, model.radius_m, o)
        if not threaded.any():
            continue
        R = geo.quat_to_matrix(o.pose.q)
        half = np.array(o.size_m) / 2
        out.append(
            Holder(
                obstacle=i,
                center_m=np.array(o.pose.p, float),
                R_world_obj=R,
                half_m=half,
                bottom_z_m=float(o.pose.p[2] - np.abs(R[2]) @ half),
                weight_n=o.mass_kg * max(-float(gravity_m_s2[2]), 0.0),
                threaded_idx=np.flatnonzero(threaded),
                mu_top=np.minimum(model.friction, o.friction),
            )
        )
    return out


class ObjectLoads:
    """What the resting objects put on each particle, cached while the particles they rest on stay put."""

    def __init__(self, holders: list[Holder], radius_m: np.ndarray):
        self.holders = holders
        self.radius_m = radius_m
        self.bottom_z_m = {hd.obstacle: hd.bottom_z_m for hd in holders}  # scene object index -> bottom z
        self._threaded_all = np.unique(np.concatenate([hd.threaded_idx for hd in holders] or [np.zeros(0, int)]))
        self._cache: tuple[bytes, tuple[np.ndarray, np.ndarray]] | None = None

    def __call__(self, x_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per particle (N,): the downward force (N) of the objects resting on it and the friction bound (N) their
        undersides add. Read only: the arrays are cached."""
        key = x_m[self._threaded_all].tobytes()  # pressed particles at rest: the same answer as last step
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1]
        n = len(x_m)
        load, top = np.zeros(n), np.zeros(n)
        for hd in self.holders:
            idx = hd.threaded_idx
            xi = x_m[idx]
            local = (xi - hd.center_m) @ hd.R_world_obj
            ok = (
                (np.abs(local[:, 0]) <= hd.half_m[0])
                & (np.abs(local[:, 1]) <= hd.half_m[1])
                & (xi[:, 2] <= hd.bottom_z_m + 2 * self.radius_m[idx])
            )
            inside = np.zeros(n, bool)
            inside[idx[ok]] = True
            c = int(ok.sum())
            if c:
                share = hd.weight_n / c
                load[inside] += share
                top[inside] += hd.mu_top[inside] * share
        self._cache = (key, (load, top))
        return load, top


def box_of(obj) -> OrientedBox:
    """The oriented box of a box-shaped rigid object (world frame)."""
    return OrientedBox(
        center_m=obj.pose.p,
        R_world_box=geo.quat_to_matrix(obj.pose.q),
        half_extents_m=np.array(obj.size_m) / 2,
    )


def push_out(
    x: np.ndarray, r: np.ndarray, box: OrientedBox, free: np.ndarray, on_table: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Move free particles whose sphere (radius ``r``) overlaps ``box`` out along the SDF normal.

    Particles resting on the table (``on_table``) are never pushed down into it: a fingertip pressing a
    rope against the table would stop on the table, so only the horizontal part of the push is kept.
    """
    d, n = box_sdf(x, box)
    hit = (d < r) & free
    if hit.any():
        x = x.copy()
        if on_table is not None:
            n = n.copy()
            n[:, 2] = np.where(on_table, np.maximum(n[:, 2], 0.0), n[:, 2])
        x[hit] += n[hit] * (r[hit] - d[hit])[:, None]
    return x, hit
