"""Objects after an action, told apart and completed with what was perceived before it.

After a stack the camera sees less of each object: the upper one hides the lower one's top, so the lower shows only
its sides and the upper shows no surface it rests on, and two objects that touch can fall into one cluster (one
colour, or two colours mixed in the voxels where they meet). A held object is partly hidden behind the fingers. A
rigid object keeps its size, so what was perceived before the action (``KnownObject``; the run's memory keeps
them) tells them apart again:

- :func:`split_merged`: a remembered object with no segment of its own, inside another remembered object's segment,
  takes the pixels nearer its remembered colour than the other's, or, for two of one colour stacked, the part
  below the height where the lower one ends (the lower one is the one that stayed where it was);
- :func:`stacked_supports`: a remembered object whose perceived height above its support is not its own rests on
  the object under it, at its top less its own height (on the lower one's top, or inside a bowl or a box, within
  its walls);
- :func:`fit_known_footprint`: a box whose top is hidden shows two sides, an L whose minimum-area rectangle is
  ambiguous (the diagonal one is as small as the true one): of the smallest, the one nearest its remembered
  footprint;
- :func:`grow_to_known`: a held or a lower box seen shorter than it is along a side (its far part behind a finger,
  or only one of its sides in view under the upper one) grows to its remembered footprint away from the camera.

Without remembered objects (the first observation of a task) every function returns what it was given.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import NamedTuple

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from simpact.core import geometry as geo
from simpact.core.observation import Observation
from simpact.core.scene import SceneSpec
from simpact.core.types import Frozen, Vec3
from simpact.perception.objects import ObjectQuery
from simpact.perception.reconstruct import RigidFit
from simpact.perception.segment import Plane, Segment, SegmenterConfig, colour_distance, mask_support, rgb_to_lab
from simpact.perception.segment.clusters import min_area_rectangle
from simpact.perception.segment.held import held_base

MIN_PIXELS = 20  # as perception's MIN_SEGMENT_PX: fewer pixels are no object
OWN_FRACTION = 0.05  # a remembered colour's share of another object's segment that is an object, not shading
REACH_M = 0.01  # the upper object's centre lies within the lower one's footprint grown by this


class KnownObject(Frozen):
    """A rigid object as perceived before the action, in the planning (table) frame: its vertical extent and
    footprint are its own whatever happens to it next; its position says where it stood."""

    name: str  # the scene name
    shape: str
    height_m: float  # vertical extent
    footprint_m: tuple[float, float]  # horizontal extents in its own frame (long, short)
    position_m: Vec3  # centre
    rgb: Vec3  # median colour, 0..1

    @property
    def bottom_m(self) -> float:
        return self.position_m[2] - self.height_m / 2


def known_objects(scene: SceneSpec) -> dict[str, KnownObject]:
    """The rigid objects of a perceived scene as :class:`KnownObject`, by scene name."""
    out = {}
    for o in scene.objects:
        R = geo.quat_to_matrix(np.asarray(o.pose.quat_wxyz, float))
        size = np.asarray(o.size_m, float)
        up = int(np.argmax(np.abs(R[2])))  # the object's axis nearest the vertical
        fp = sorted((float(v) for v in np.delete(size, up)), reverse=True)
        out[o.name] = KnownObject(
            name=o.name,
            shape=o.shape,
            height_m=float(np.abs(R[2]) @ size),
            footprint_m=(fp[0], fp[1]),
            position_m=geo.vec3(o.pose.position),
            rgb=geo.vec3(o.rgba[:3]),
        )
    return out


class Resting(NamedTuple):
    """What a stacked object rests on: its height above the table, its flat pixel indices and its query name."""

    height_m: float
    pixels: np.ndarray
    on: str


def _tolerance_m(height_m: float) -> float:
    """How far a perceived height may stray from a remembered one and still be that object's own."""
    return max(0.005, 0.1 * height_m)


def _heights(P_all: np.ndarray, plane: Plane, mask: np.ndarray, above_m: float) -> tuple[np.ndarray, np.ndarray]:
    """The finite points of a mask higher than ``above_m`` above the table, with their flat pixel indices."""
    pix = np.flatnonzero(np.asarray(mask, bool).ravel())
    P = P_all[pix]
    ok = np.isfinite(P[:, 2])
    pix, P = pix[ok], P[ok]
    up = plane.height(P) > above_m
    return P[up], pix[up]


def _single(queries: Sequence[ObjectQuery], segs: Sequence[Segment]) -> dict[str, Segment | None]:
    """The rigid single (not plural) queries perception has a segment for, by name, each with its best segment."""
    best: dict[str, Segment] = {}
    for sg in segs:
        if sg.member is None and (sg.name not in best or sg.score > best[sg.name].score):
            best[sg.name] = sg
    return {q.name: best.get(q.name) for q in queries if q.kind == "rigid" and not q.plural}


def split_merged(
    observation: Observation,
    plane: Plane,
    queries: Sequence[ObjectQuery],
    segs: Sequence[Segment],
    known: Mapping[str, KnownObject],
    cfg: SegmenterConfig,
) -> tuple[Segment, ...]:
    """``segs`` with a remembered object that has no segment split out of another remembered object's segment
    (see the module docstring); unchanged without one."""
    segs = tuple(segs)
    by_query = {q.name: q for q in queries if q.kind == "rigid" and not q.plural and q.scene_name in known}
    if len(by_query) < 2:
        return segs
    best = _single(queries, segs)
    P_all = observation.points_world().reshape(-1, 3)
    rgb = observation.rgb.reshape(-1, 3).astype(float)
    H, W = observation.depth_m.shape
    replaced: dict[str, Segment] = {}
    for b_name, qb in by_query.items():
        sb = replaced.get(b_name) or best.get(b_name)
        if sb is not None and int(sb.mask.sum()) >= MIN_PIXELS:
            continue
        kb = known[qb.scene_name]
        for a_name, qa in by_query.items():
            sa = replaced.get(a_name) or best.get(a_name)
            if a_name == b_name or sa is None:
                continue
            ka = known[qa.scene_name]
            P, pix = _heights(P_all, plane, sa.mask, cfg.above_table_m)
            if len(pix) < 2 * MIN_PIXELS:
                continue
            lab_a, lab_b = (rgb_to_lab(np.asarray(k.rgb, float) * 255.0) for k in (ka, kb))
            split: np.ndarray | None
            if float(colour_distance(lab_a, lab_b)) >= cfg.absorb_colour:
                lab = rgb_to_lab(rgb[pix])
                split = colour_distance(lab, lab_b) < colour_distance(lab, lab_a)
            else:
                split = _lower_or_upper(P, plane.height(P), ka, kb)
            if split is None or min(split.sum(), (~split).sum()) < max(MIN_PIXELS, OWN_FRACTION * len(pix)):
                continue
            mine_b = split
            ma, mb = np.zeros(H * W, bool), np.zeros(H * W, bool)
            ma[pix[~mine_b]], mb[pix[mine_b]] = True, True
            replaced[a_name] = Segment(a_name, ma.reshape(H, W), sa.score)
            replaced[b_name] = Segment(b_name, mb.reshape(H, W), sa.score)
            break
    if not replaced:
        return segs
    kept = tuple(sg for sg in segs if sg.name not in replaced or sg.member is not None)
    return kept + tuple(replaced.values())


def _lower_or_upper(P: np.ndarray, h: np.ndarray, ka: KnownObject, kb: KnownObject) -> np.ndarray | None:
    """For one segment of one colour holding a stack of ``ka`` and ``kb``: which of its points (N,) are ``kb``'s,
    or None when its top is not where the two stacked would end. The lower one stayed where it was (the nearer
    to the segment's centre), and ends its remembered height above where it stood."""
    centre = np.median(P[:, :2], axis=0)
    da, db = (float(np.linalg.norm(centre - np.asarray(k.position_m[:2]))) for k in (ka, kb))
    lower, upper = (ka, kb) if da <= db else (kb, ka)
    split = lower.bottom_m + lower.height_m
    top = float(np.percentile(h, 98))
    if abs(top - (split + upper.height_m)) > _tolerance_m(lower.height_m + upper.height_m):
        return None
    below = h <= split
    return below if lower is kb else ~below


def stacked_supports(
    observation: Observation,
    plane: Plane,
    queries: Sequence[ObjectQuery],
    segs: Sequence[Segment],
    known: Mapping[str, KnownObject],
    cfg: SegmenterConfig,
    exclude_pixels: np.ndarray | None = None,
) -> dict[str, Resting]:
    """Query name -> what it rests on (:class:`Resting`), for each remembered object that rests on another (see
    the module docstring). Objects hanging from the jaws rest on nothing and are left out; ``exclude_pixels`` (the
    robot's) support nothing, as for ``segment.mask_support``."""
    if not known:
        return {}
    P_all = observation.points_world().reshape(-1, 3)
    stats = {}
    for name, sg in _single(queries, segs).items():
        if sg is None:
            continue
        P, pix = _heights(P_all, plane, sg.mask, cfg.above_table_m)
        if len(pix) < MIN_PIXELS:
            continue
        h = plane.height(P)
        centre, size, theta, _ = min_area_rectangle(P[:, :2])
        stats[name] = (sg, P, pix, float(np.percentile(h, 2)), float(np.percentile(h, 98)), (centre, size, theta))
    by_query = {q.name: q for q in queries}
    out: dict[str, Resting] = {}
    for u_name, (sg, P, _, _, top, _) in stats.items():
        k = known.get(by_query[u_name].scene_name)
        if k is None:
            continue
        now, _ = mask_support(observation, plane, sg.mask, cfg, exclude_pixels)
        tol = _tolerance_m(k.height_m)
        if abs(top - now - k.height_m) <= tol:
            continue  # its own height where it is
        if held_base(observation, plane, sg.mask, now, cfg.above_table_m) is not None:
            continue
        bottom = top - k.height_m
        centre = np.median(P[:, :2], axis=0)
        under = [
            (l_top, l_base, l_pix, l_name)
            for l_name, (_, _, l_pix, l_base, l_top, rect) in stats.items()
            if l_name != u_name and l_top < top - tol and l_base < bottom + tol and _within(centre, rect, REACH_M)
        ]
        if under:
            l_top, l_base, l_pix, l_name = max(under, key=lambda u: u[0])
            # the lower one's top edge is partly hidden under the upper one: its visible top may fall short
            out[u_name] = Resting(float(np.clip(bottom, l_base, l_top + tol)), l_pix, l_name)
    return out


def _within(xy: np.ndarray, rect, reach_m: float) -> bool:
    centre, (a, b), theta = rect
    c, s = np.cos(theta), np.sin(theta)
    local = (np.asarray(xy, float) - centre) @ np.array([[c, -s], [s, c]])
    return bool(np.all(np.abs(local) <= np.array([a, b]) / 2 + reach_m))


def fit_known_footprint(
    fit: RigidFit, points_world: np.ndarray, known: KnownObject, area_slack: float = 0.15
) -> RigidFit:
    """A box fit whose footprint rectangle is re-chosen among the near-smallest (within ``area_slack`` of the
    minimum area) enclosing rectangles of its points (N, 3) as the one nearest the remembered footprint; the fit
    itself when that is the one it has, or for any other shape."""
    if fit.shape != "box" or len(points_world) < 3:
        return fit
    xy = np.asarray(points_world, float)[:, :2]
    try:
        H = xy[ConvexHull(xy).vertices]
    except QhullError:
        return fit
    e = np.diff(np.vstack([H, H[:1]]), axis=0)
    ang = np.unique(np.mod(np.arctan2(e[:, 1], e[:, 0]), np.pi / 2))
    c, s = np.cos(ang), np.sin(ang)
    R = np.stack([np.stack([c, s], -1), np.stack([-s, c], -1)], 1)  # (A, 2, 2) world -> rectangle
    proj = np.einsum("aij,nj->ani", R, H)
    lo, hi = proj.min(1), proj.max(1)
    ext = hi - lo
    area = np.prod(ext, axis=1)
    want = np.sort(np.asarray(known.footprint_m, float))
    miss = np.abs(np.sort(ext, axis=1) - want).max(axis=1)
    miss[area > (1.0 + area_slack) * area.min()] = np.inf
    k = int(np.argmin(miss))
    have = np.abs(np.sort(np.asarray(fit.size_m[:2], float)) - want).max()
    if miss[k] >= have - 1e-4:
        return fit
    centre = R[k].T @ ((hi[k] + lo[k]) / 2)
    T = geo.make_transform(geo.rpy_to_matrix(0.0, 0.0, float(ang[k])), np.array([*centre, fit.T_world_obj[2, 3]]))
    size = np.array([ext[k][0], ext[k][1], fit.size_m[2]])
    return replace(fit, size_m=size, T_world_obj=T, note="footprint chosen by the size perceived before the action")


def grow_to_known(fit: RigidFit, known: KnownObject, camera_pos_world: np.ndarray) -> RigidFit:
    """A box fit whose horizontal sides, each shorter than the remembered one of the same rank (short, long) by
    more than the tolerance, grow to it on the side away from the camera (the part out of sight); the fit itself
    otherwise, or for any other shape."""
    if fit.shape != "box":
        return fit
    T = np.array(fit.T_world_obj, float)
    size = np.array(fit.size_m, float)
    want = np.sort(np.asarray(known.footprint_m, float))
    grown = False
    for rank, ax in enumerate(np.argsort(size[:2])):
        short_m = float(want[rank] - size[ax])
        if short_m <= _tolerance_m(float(want[rank])):
            continue
        u = T[:3, ax]
        away = 1.0 if float(u @ (T[:3, 3] - np.asarray(camera_pos_world, float))) >= 0.0 else -1.0
        T[:3, 3] += away * u * short_m / 2
        size[ax] = want[rank]
        grown = True
    if not grown:
        return fit
    return replace(fit, size_m=size, T_world_obj=T, note="grown away from the camera to the size perceived before")
