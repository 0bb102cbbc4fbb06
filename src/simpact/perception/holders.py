"""Supports the instruction implies: what holds a rope's end ("the free end"), and the surface under an object
that no query names."""

from __future__ import annotations

from collections.abc import Collection

import numpy as np
from scipy.spatial import cKDTree

from simpact.core import geometry as geo
from simpact.core.observation import Observation
from simpact.core.scene import RigidObject
from simpact.perception.objects import ObjectQuery
from simpact.perception.particles import rope_centreline
from simpact.perception.segment import Segment, SegmenterConfig, is_rope_name, mask_support


def rope_end_supports(
    observation: Observation,
    queries: tuple[ObjectQuery, ...],
    segs,
    ts,
    touch_m: float = 0.04,
) -> tuple[tuple[ObjectQuery, ...], tuple]:
    """Support queries and segments for objects holding a rope's end.

    "The free end" in the instruction implies that the other end is held: every unclaimed object resting on the table
    (seen below 5 cm) whose points come within ``touch_m`` (xy) of a rope end becomes a support named "clamp" (a heavy
    block holding the rope; 4 cm, since a tall holder hides the rope just beside it). Without that phrase nothing is
    added.
    """
    from simpact.perception.segment import Segment

    if "free end" not in observation.instruction.lower():
        return (), ()
    claimed = {j for v in ts.assignment.values() for j in v}
    H, W = observation.depth_m.shape
    out_q: list[ObjectQuery] = []
    out_s: list[Segment] = []
    for q in queries:
        if q.kind != "deformable" or not is_rope_name(q.name) or q.name not in ts.assignment:
            continue
        pts = np.vstack([ts.clusters[j].points_world for j in ts.assignment[q.name]])
        ends = rope_centreline(pts, 0.012, 0.0).points_m[[0, -1], :2]
        for c in ts.clusters:
            if c.index in claimed or c.base_m > 0.05:  # not the gripper hanging above
                continue
            if float(cKDTree(c.points_world[:, :2]).query(ends)[0].min()) < touch_m:
                mask = np.zeros(H * W, bool)
                mask[c.pixel_index] = True
                name = "clamp" if not out_q else f"clamp_{len(out_q)}"
                out_q.append(ObjectQuery(name=name, kind="rigid", shape="box", role="support"))
                out_s.append(Segment(name, mask.reshape(H, W), 1.0))
                claimed.add(c.index)
    return tuple(out_q), tuple(out_s)


def surface_supports(
    observation: Observation,
    queries: tuple[ObjectQuery, ...],
    segs,
    ts,
    cfg: SegmenterConfig,
    wall_m: float = 0.015,
    settled: Collection[str] = (),
) -> tuple[tuple[ObjectQuery, ...], tuple]:
    """Support queries and segments for the surfaces rigid objects rest on that no query names (the bin a can lies
    in when the instruction does not mention it), so the simulated object has its floor under it.

    The support is the tabletop cluster holding most of the surface's points (``segment.mask_support``) when no
    segment covers it yet; it is named "support of <object>", an open box (fixed) when it rises more than
    ``wall_m`` above the surface (a bin's walls), else a box (a raised platform). Queries named in ``settled``
    already have their support (another scene object, as for a stacked object).
    """
    from simpact.perception.segment import Segment

    H, W = observation.depth_m.shape
    owner = np.full(H * W, -1)
    for c in ts.clusters:
        owner[c.pixel_index] = c.index
    taken = np.zeros(H * W, bool)
    for sg in segs:
        taken |= sg.mask.ravel()
    by_name = {q.name: q for q in queries}
    out_q, out_s = [], []
    for sg in segs:
        q = by_name.get(sg.name)
        if q is None or q.kind != "rigid" or q.role == "support" or q.name in settled or sg.mask.sum() < 20:
            continue
        level, pix = mask_support(observation, ts.plane, sg.mask, cfg, ts.robot_pixels)
        own = owner[pix]
        if level == 0.0 or (own >= 0).sum() <= 0.5 * len(pix):
            continue
        c = ts.clusters[int(np.bincount(own[own >= 0]).argmax())]
        if taken[c.pixel_index].mean() > 0.5:
            continue  # already in the scene (a named bin, or another object's support)
        mask = np.zeros(H * W, bool)
        mask[c.pixel_index] = True
        taken |= mask
        name = f"support of {q.name}"[:60]
        shape = "open_box" if c.height_m > level + wall_m else "box"
        out_q.append(ObjectQuery(name=name, kind="rigid", shape=shape, role="support"))
        out_s.append(Segment(name, mask.reshape(H, W), 1.0))
    return tuple(out_q), tuple(out_s)


def _support_owner(pixels: np.ndarray, masks: dict[str, np.ndarray], own: str) -> str:
    """The scene object whose mask holds most of a support's pixels, else "surface" (a support not in the scene)."""
    best, best_n = "surface", 0
    for name, m in masks.items():
        n = int(m.ravel()[pixels].sum()) if name != own else 0
        if n > best_n:
            best, best_n = name, n
    return best if best_n > 0.5 * len(pixels) else "surface"


def _extend_under_holder(
    X: np.ndarray, spacing_m: float, holders: list[RigidObject], reach_m: float = 0.04
) -> np.ndarray:
    """The rope (free end first) continued along its last tangent under the fixed object it runs into, until one
    particle lies inside that object's footprint: the visible rope stops at the holder's face, the rope does not."""
    for o in holders:
        R = geo.quat_to_matrix(np.array(o.pose.quat_wxyz))[:2, :2]
        half = np.array(o.size_m[:2]) / 2

        def inside(p):
            return bool(np.all(np.abs((p[:2] - o.pose.position[:2]) @ R) < half))  # noqa: B023 - used in this iteration only

        t = X[-1, :2] - X[-2, :2]
        t = t / max(float(np.linalg.norm(t)), 1e-9)
        added = []
        p = X[-1].copy()
        for _ in range(int(reach_m / spacing_m)):
            p = p.copy()
            p[:2] += spacing_m * t
            added.append(p)
            if inside(p):
                return np.vstack([X, added])
    return X
