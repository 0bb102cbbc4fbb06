"""Assignment: each query to one cluster (plural groups to several) by colour words and shape cues, Hungarian."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

from simpact.perception.objects import ObjectQuery
from simpact.perception.segment.clusters import Cluster, SegmenterConfig
from simpact.perception.segment.colour import (
    MIN_HUE_CHROMA,
    colour_distance,
    hue_difference_deg,
    name_colour,
    name_colours,
    named_colour_distance,
)
from simpact.perception.segment.priors import _shape_cost, is_rope_name, noun_prior, similar_class, size_excess


def assign(
    queries: Sequence[ObjectQuery],
    clusters: Sequence[Cluster],
    absorb_colour: float = 20.0,
    config: SegmenterConfig | None = None,
    taken: frozenset[int] = frozenset(),
) -> tuple[dict[str, tuple[int, ...]], dict[str, float]]:
    """Assign each query one cluster (Hungarian, on colour and shape costs); plural group queries then take
    every unclaimed cluster of their reference's class (one member each); deformables last absorb the
    unclaimed clusters of their colour (a rope split by an occluder, a scattered pile of beans). Clusters in
    ``taken`` (by index: already another object's, e.g. grounded by the VLM) go to no query."""
    if not clusters or not queries:
        return {}, {}
    cfg = config or SegmenterConfig()
    single = [q for q in queries if not q.plural]
    cost = np.zeros((len(single), len(clusters)))
    for i, q in enumerate(single):
        ref = name_colour(q.name)
        for j, c in enumerate(clusters):
            col = 0.0 if ref is None else named_colour_distance(ref, c.lab) / 40.0
            size_bonus = -0.05 * np.log1p(len(c.points_world) / 500.0)  # prefer larger clusters on ties
            prior = noun_prior(q.name) if q.kind == "rigid" else None
            size = 0.0 if prior is None else min(size_excess(prior, c), 1.0)
            cost[i, j] = col + 0.5 * _shape_cost(q, c) + size + size_bonus
    far = np.zeros_like(cost, bool)
    for i, q in enumerate(single):
        if q.kind != "deformable":  # a rigid object is one connected piece, never a scatter of fragments
            far[i] = [c.scatter for c in clusters]
        prior = noun_prior(q.name) if q.kind == "rigid" else None
        if prior is not None:  # "the soda can" is never a table-sized rim or a crumb
            far[i] |= np.array([size_excess(prior, c) > cfg.max_size_excess for c in clusters])
        ref = name_colour(q.name)
        if ref is None:
            continue
        d = np.array([named_colour_distance(ref, c.lab) for c in clusters])
        far[i] |= d > cfg.max_named_colour_distance
        if q.kind == "deformable" and not is_rope_name(q.name):
            # A pile or lump is lower than wide: an upright object of a merely similar colour is not it.
            upright = np.array([c.height_m > 1.2 * max(c.rect_size_m[1], 1e-6) for c in clusters])
            far[i] |= upright & (d > absorb_colour)
    if taken:
        far[:, [j for j, c in enumerate(clusters) if c.index in taken]] = True
    rows, cols = linear_sum_assignment(np.where(far, cost + 1e3, cost))
    pairs = [(i, j) for i, j in zip(rows, cols, strict=True) if not far[i, j]]
    out: dict[str, tuple[int, ...]] = {single[i].name: (int(clusters[j].index),) for i, j in pairs}
    costs = {single[i].name: float(cost[i, j]) for i, j in pairs}
    claimed = {j for v in out.values() for j in v} | set(taken)
    manipulated = next((q.name for q in single if q.role == "manipulated"), single[0].name if single else None)
    for q in queries:
        if not q.plural:
            continue
        like = q.similar_to or manipulated
        if like not in out:
            continue
        ref_cluster = clusters[out[like][0]]
        members = [
            c
            for c in clusters
            if c.index not in claimed
            and not c.scatter
            and similar_class(ref_cluster, c, cfg.group_height_ratio, cfg.group_width_ratio, cfg.group_circularity_step)
        ]
        members.sort(key=lambda c: float(np.median(c.points_world[:, 1])))  # a stable order: along world y
        members = members[: q.max_members]
        if members:
            out[q.name] = tuple(c.index for c in members)
            costs[q.name] = 0.0
            claimed.update(out[q.name])
    for q in single:
        if q.shape != "open_box" or q.name not in out:
            continue
        # A container seen from above can fall apart into pieces (a dustpan's wing beside its shaded tray): its
        # unclaimed pieces of the same hue within 3 cm join it. Hue (the a*b* angle), since shading changes
        # lightness and chroma between a lit wing and a shaded tray.
        first = clusters[out[q.name][0]]
        tree = cKDTree(first.points_world[:, :2])

        def same_hue(lab_a, lab_b) -> bool:
            if min(np.hypot(*lab_a[1:]), np.hypot(*lab_b[1:])) < MIN_HUE_CHROMA:  # greyish: hue undefined
                return bool(colour_distance(lab_a, lab_b) < absorb_colour)
            return bool(hue_difference_deg(lab_a, lab_b) < 15.0)

        extra = tuple(
            c.index
            for c in clusters
            if c.index not in claimed
            and same_hue(first.lab, c.lab)
            and float(tree.query(c.points_world[:, :2])[0].min()) < 0.03
        )
        out[q.name] += extra
        claimed.update(extra)
    for q in single:
        cols = name_colours(q.name)
        if q.kind != "rigid" or len(cols) < 2 or q.name not in out:
            continue
        # A two-coloured object ("the red and blue peg") is split by the colour-coherent linking: its unclaimed
        # pieces of the name's colours that touch it (within 1.5 cm) join it, repeatedly (a striped object).
        grown = True
        while grown:
            grown = False
            tree = cKDTree(np.vstack([clusters[j].points_world for j in out[q.name]]))
            for c in clusters:
                if c.index in claimed or c.scatter:
                    continue
                if min(named_colour_distance(col, c.lab) for col in cols) > cfg.max_named_colour_distance:
                    continue
                if float(tree.query(c.points_world)[0].min()) < 0.015:
                    out[q.name] += (c.index,)
                    claimed.add(c.index)
                    grown = True
                    break
    for q in single:
        if q.kind != "deformable" or q.name not in out:
            continue
        lab0 = clusters[out[q.name][0]].lab
        # Only pieces that look like the same stuff (a rope's other part, a stray pile of beans), not an
        # upright object that happens to share the colour.
        extra = tuple(
            c.index
            for c in clusters
            if c.index not in claimed and colour_distance(lab0, c.lab) < absorb_colour and _shape_cost(q, c) <= 0.25
        )
        out[q.name] += extra
        claimed.update(extra)
    return out, costs
