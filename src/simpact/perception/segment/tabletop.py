"""The offline default segmenter: the table plane, clusters, then the assignment of the queries."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from simpact.core.observation import Observation
from simpact.perception.objects import ObjectQuery
from simpact.perception.segment.assign import assign
from simpact.perception.segment.clusters import (
    Cluster,
    SegmenterConfig,
    TableScene,
    min_area_rectangle,
    on_outline,
    table_outline,
)
from simpact.perception.segment.colour import colour_distance, rgb_to_lab
from simpact.perception.segment.held import hangs_from_jaws
from simpact.perception.segment.plane import Plane, fit_table_plane
from simpact.perception.segment.protocol import Segment
from simpact.perception.segment.robot_mask import robot_components, robot_points, robot_reason
from simpact.perception.segment.supports import container_low_pixels, support_level

SUPPORT_BAND_M = 0.04  # the support lies within this of the table frame's z = 0


def find_clusters(obs: Observation, cfg: SegmenterConfig) -> TableScene:
    """Table plane, then colour-coherent connected clusters of the points above it, each with the surface it rests
    on; clusters that are the robot go to ``TableScene.robot`` (see :func:`robot_reason`)."""
    P = obs.points_world().reshape(-1, 3)
    valid = np.isfinite(P[:, 2])
    self_hit = np.zeros(len(P), bool)
    if cfg.self_filter_margin_m is not None:
        self_hit[valid] = robot_points(P[valid], obs.gripper, cfg.self_filter_margin_m)
    valid &= ~self_hit
    idx = np.flatnonzero(valid)
    Pv = P[valid]
    plane, inl = fit_table_plane(Pv, cfg.plane_threshold_m, seed=cfg.seed)
    if abs(plane.offset_m / plane.normal[2]) > SUPPORT_BAND_M:
        # The largest plane is another surface (the floor below bins on stands): the support is the plane the
        # table frame puts at z = 0 (``perception.frame`` chose it by the workspace's reach).
        inl = np.abs(Pv[:, 2]) < cfg.plane_threshold_m
        if inl.sum() >= 100:
            sigma = 1.4826 * float(np.median(np.abs(Pv[inl, 2])))
            plane = Plane(np.array([0.0, 0.0, 1.0]), 0.0, float(inl.mean()), residual_m=sigma)
    tb = Pv[inl]
    bounds = ((float(tb[:, 0].min()), float(tb[:, 0].max())), (float(tb[:, 1].min()), float(tb[:, 1].max())))
    h = plane.height(Pv)
    above = (h > cfg.above_table_m) & (h < cfg.max_height_m)
    # Only points over the table's extent (not the floor or the robot beyond it).
    above &= (Pv[:, 0] >= bounds[0][0]) & (Pv[:, 0] <= bounds[0][1])
    above &= (Pv[:, 1] >= bounds[1][0]) & (Pv[:, 1] <= bounds[1][1])
    if cfg.region_xy_m is not None:
        (x0, x1), (y0, y1) = cfg.region_xy_m
        above &= (Pv[:, 0] >= x0) & (Pv[:, 0] <= x1) & (Pv[:, 1] >= y0) & (Pv[:, 1] <= y1)
    ia = np.flatnonzero(above)  # index into Pv of each point A
    A, pix = Pv[above], idx[above]
    if len(A) == 0:
        return TableScene(plane, (), bounds, robot_pixels=np.flatnonzero(self_hit))
    rules = cfg.self_filter_margin_m is not None and cfg.robot_rules
    if rules:
        base_xy = None if obs.robot_base is None else np.asarray(obs.robot_base.position[:2], float)
        rc = robot_components(Pv, h, obs.gripper, base_xy, cfg)
        on_robot = rc.arm | rc.base
    else:
        rc, on_robot = None, np.zeros(len(Pv), bool)
    lab = rgb_to_lab(obs.rgb.reshape(-1, 3)[pix].astype(float))
    key = np.floor(A / cfg.voxel_m).astype(np.int64)
    key -= key.min(0)
    span = key.max(0) + 1
    flat = (key[:, 0] * span[1] + key[:, 1]) * span[2] + key[:, 2]  # one int per voxel: 1-D unique is fast
    _, vox_of, counts = np.unique(flat, return_inverse=True, return_counts=True)
    vox_of = vox_of.ravel()
    nv = len(counts)
    centre = np.zeros((nv, 3))
    np.add.at(centre, vox_of, A)
    centre /= counts[:, None]
    vlab = np.zeros((nv, 3))
    np.add.at(vlab, vox_of, lab)
    vlab /= counts[:, None]
    vrgb = np.zeros((nv, 3))
    np.add.at(vrgb, vox_of, obs.rgb.reshape(-1, 3)[pix].astype(float) + 1.0)
    chroma = vrgb[:, :2] / vrgb.sum(1, keepdims=True)
    pairs = cKDTree(centre).query_pairs(cfg.link_m, output_type="ndarray")
    if len(pairs):
        a, b = pairs[:, 0], pairs[:, 1]
        keep = (np.linalg.norm(chroma[a] - chroma[b], axis=1) < cfg.max_chroma_step) & (
            np.abs(vlab[a, 0] - vlab[b, 0]) < cfg.max_lightness_step
        )
        pairs = pairs[keep]
    g = (
        coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(nv, nv))
        if len(pairs)
        else coo_matrix((nv, nv))
    )
    ncomp, comp = connected_components(g, directed=False)
    sizes = np.bincount(comp, minlength=ncomp)
    hA = plane.height(A)
    comp_of_point = comp[vox_of]
    groups = [(comp_of_point == c, False) for c in np.flatnonzero(sizes >= cfg.min_cluster_voxels)]
    frag = np.flatnonzero((sizes >= cfg.min_fragment_voxels) & (sizes < cfg.min_cluster_voxels))
    if len(frag) and rules:
        # Bits of the robot (an arm seen in pieces between occluders) are never strewn stuff.
        frag = np.array([c for c in frag if on_robot[ia[comp_of_point == c]].mean() < 0.5], np.int64)
    if len(frag):
        # Scattered pieces of one colour near each other: greedy grouping, largest fragment first, by median
        # colour and distance to that fragment. Pieces of the table's own colour are depth noise, not objects:
        # the colour of the table around each piece, so that a wood grain's dark and light stripes both count.
        flab = np.array([np.median(lab[comp_of_point == c], axis=0) for c in frag])
        fxy = np.array([np.median(A[comp_of_point == c, :2], axis=0) for c in frag])
        table_xy, table_rgb = tb[:, :2], obs.rgb.reshape(-1, 3)[idx[inl]].astype(float)
        near = cKDTree(table_xy).query_ball_point(fxy, 0.02)
        table_lab_med = rgb_to_lab(np.median(table_rgb, axis=0))
        tlab = np.array(
            [rgb_to_lab(np.median(table_rgb[nb], axis=0)) if len(nb) >= 10 else table_lab_med for nb in near]
        )
        left = (colour_distance(flab, tlab) >= cfg.absorb_colour / 2) & (
            colour_distance(flab, table_lab_med) >= cfg.absorb_colour / 2
        )
        for i in np.argsort(-sizes[frag]):
            if not left[i]:
                continue
            same = (
                left
                & (colour_distance(flab, flab[i]) < cfg.absorb_colour / 2)
                & (np.linalg.norm(fxy - fxy[i], axis=1) < cfg.fragment_reach_m)
            )
            left &= ~same
            if sizes[frag[same]].sum() >= cfg.min_scatter_voxels:
                groups.append((np.isin(comp_of_point, frag[same]), True))
    group_of = np.full(len(Pv), -1)  # which group each point belongs to (for naming supports)
    for k, (sel, _) in enumerate(groups):
        group_of[ia[sel]] = k
    xy_all = Pv[:, :2]
    raw, supports = [], []
    for k, (sel, scattered) in enumerate(groups):
        pts = A[sel]
        xy = pts[:, :2]
        _, rect, _, area = min_area_rectangle(xy)
        bright = lab[sel][lab[sel][:, 0] >= np.median(lab[sel][:, 0])]  # lit faces carry the true colour
        base = float(np.percentile(hA[sel], 2))
        sup, sup_idx = support_level(xy, base, xy_all, h, (group_of == k) | on_robot, cfg, plane.residual_m)
        if rules and hangs_from_jaws(pts, obs.gripper, base, sup):
            sup, sup_idx = base, np.zeros(0, np.int64)  # held: it rests on nothing, its height is its own
        owners = group_of[sup_idx]
        owner = int(np.bincount(owners[owners >= 0]).argmax()) if (owners >= 0).sum() > 0.5 * len(owners) > 0 else None
        supports.append(owner)
        raw.append(
            Cluster(
                index=k,
                points_world=pts,
                pixel_index=pix[sel],
                lab=np.median(bright, axis=0),
                height_m=float(np.percentile(hA[sel], 98)),
                footprint_area_m2=area,
                rect_size_m=rect,
                base_m=base,
                scatter=scattered,
                support_m=sup,
            )
        )
    outline = table_outline(tb[:, :2]) if cfg.rim_min_length_m is not None else None
    robot: list[Cluster] = []
    rim: list[Cluster] = []
    kept: list[int] = []
    for k, (c, (sel, _)) in enumerate(zip(raw, groups, strict=True)):
        why = (
            robot_reason(obs, c, None if rc is None else (rc.arm[ia[sel]].mean(), rc.base[ia[sel]].mean()), cfg)
            if rules
            else ""
        )
        if why:
            robot.append(replace(c, index=len(robot), robot=why))
        elif (
            outline is not None
            and cfg.rim_min_length_m is not None
            and c.rect_size_m[0] >= cfg.rim_min_length_m
            and on_outline(c.points_world[:, :2], outline).mean() >= 0.9
        ):
            rim.append(replace(c, index=len(rim)))
        else:
            kept.append(k)
    new_index = {k: i for i, k in enumerate(kept)}
    clusters = tuple(
        replace(raw[k], index=i, support_index=None if (s := supports[k]) is None else new_index.get(s))
        for i, k in enumerate(kept)
    )
    robot_pix = np.concatenate([np.flatnonzero(self_hit), *[c.pixel_index for c in robot]])
    return TableScene(plane, clusters, bounds, robot=tuple(robot), robot_pixels=robot_pix, rim=tuple(rim))


Locator = Callable[[Observation, TableScene, Sequence[ObjectQuery], dict[str, tuple[int, ...]]], dict[str, np.ndarray]]


class TabletopSegmenter:
    """The offline default segmenter (see the module docstring). ``last_scene`` keeps the plane and clusters.

    ``locate`` (optional, ``perception.grounding.Grounder``) is asked, after the assignment, for the masks of the
    objects colour and shape cannot decide; those objects take its masks and the clusters they cover, and the
    others are assigned again among the clusters left."""

    def __init__(self, config: SegmenterConfig | None = None, locate: Locator | None = None):
        self.config = config or SegmenterConfig()
        self.locate = locate
        self.last_scene: TableScene | None = None

    def segment(self, observation: Observation, queries: Sequence[ObjectQuery]) -> tuple[Segment, ...]:
        ts = find_clusters(observation, self.config)
        amap, costs = assign(queries, ts.clusters, self.config.absorb_colour, self.config)
        grounded = self.locate(observation, ts, queries, amap) if self.locate is not None else {}
        if grounded:
            covered = {n: _covered(ts, m) for n, m in grounded.items()}
            taken = frozenset(j for v in covered.values() for j in v)
            rest = [q for q in queries if q.name not in grounded]
            amap, costs = assign(rest, ts.clusters, self.config.absorb_colour, self.config, taken=taken)
            amap.update(covered)
            costs.update({n: 0.0 for n in grounded})
        self.last_scene = replace(ts, assignment=amap, costs=costs)
        H, W = observation.depth_m.shape
        segs = []
        for q in queries:
            if q.name not in amap:
                continue
            score = float(1.0 / (1.0 + max(costs[q.name], 0.0)))
            if q.plural:
                for k, j in enumerate(amap[q.name]):
                    mask = np.zeros(H * W, bool)
                    mask[ts.clusters[j].pixel_index] = True
                    segs.append(Segment(q.name, mask.reshape(H, W), score, member=k))
                continue
            if q.name in grounded:
                mask = grounded[q.name].copy()
            else:
                mask = np.zeros(H * W, bool)
                for j in amap[q.name]:
                    mask[ts.clusters[j].pixel_index] = True
            if q.shape == "open_box":
                mask[
                    container_low_pixels(observation, ts.plane, [ts.clusters[j] for j in amap[q.name]], self.config)
                ] = True
            segs.append(Segment(q.name, mask.reshape(H, W), score))
        return tuple(segs)


def _covered(ts: TableScene, mask: np.ndarray) -> tuple[int, ...]:
    """The clusters at least half inside a (flat) mask."""
    return tuple(c.index for c in ts.clusters if len(c.pixel_index) and mask[c.pixel_index].mean() >= 0.5)
