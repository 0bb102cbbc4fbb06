"""Shape and size cues of a query's noun: ropes, typical sizes ('can', 'puck', 'wall'), shape costs and size classes."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from simpact.perception.objects import ObjectQuery
from simpact.perception.segment.clusters import Cluster
from simpact.perception.segment.colour import name_colour

ROPE_WORDS = ("rope", "cable", "string", "cord")


def is_rope_name(name: str) -> bool:
    """Whether an object name means a rope-like (long, thin) deformable."""
    return any(w in name.lower() for w in ROPE_WORDS)


def _bent_elongation(c: Cluster, cell_m: float = 0.005) -> float:
    """Length over width of a thin thing lying bent (a rope laid in a U or a loop, whose footprint rectangle is
    square): the area it covers (5 mm cells) over its width squared, the width being its height above the support
    (a rope's diameter). Only for a footprint it fills sparsely (under half of its rectangle): a flat mat covers
    its own, and is no rope however thin."""
    xy = np.asarray(c.points_world, float)[:, :2]
    if len(xy) < 3:
        return 0.0
    area = len(np.unique(np.floor(xy / cell_m).astype(np.int64), axis=0)) * cell_m**2
    a, b = c.rect_size_m
    if area > 0.5 * a * b:
        return 0.0
    w = max(c.height_above_support_m, cell_m)
    return float(area / w**2)


def _shape_cost(q: ObjectQuery, c: Cluster) -> float:
    """0 for a cluster that looks like the query's class, up to about 1 for one that does not."""
    name = q.name.lower()
    if q.kind == "deformable":
        grounded = float(np.clip((c.base_m - 0.01) / 0.02, 0.0, 1.0))  # lies on the table, not hangs above it
        if is_rope_name(name):  # long and thin, straight or bent
            return float(np.clip(1.0 - (max(c.elongation, _bent_elongation(c)) - 2.0) / 6.0, 0.0, 1.0)) + grounded
        # Blobs and piles (dough, beans): not long, resting on the table, and low and flat (lower than wide),
        # unlike the upright primitives around them. A heuristic of the offline path, which matters most when
        # the name has no colour word ("the Play-Doh"); a VLM or foundation segmenter would name the object.
        flat = float(np.clip((c.height_m / max(c.rect_size_m[1], 1e-6) - 0.9) / 0.3, 0.0, 1.0))
        cost = 0.3 * float(np.clip((c.elongation - 2.5) / 3.0, 0.0, 1.0)) + grounded + 0.5 * flat
        if name_colour(q.name) is None:
            # No colour to go by: a hand-rolled lump or log is not the near-square or round footprint of a
            # manufactured block, can or ball (the primitives around it).
            cost += 0.4 * float(np.clip((1.6 - c.elongation) / 0.3, 0.0, 1.0))
        return cost
    prior = noun_prior(q.name)
    shape = q.shape or (prior.shape if prior is not None else None)
    if shape in ("cylinder", "bowl", "sphere"):
        return float(np.clip(abs(c.circularity - np.pi / 4) / 0.2, 0.0, 1.0))
    if shape in ("box", "open_box"):
        return float(np.clip((1.0 - c.circularity) / 0.2, 0.0, 1.0))
    return 0.0


@dataclass(frozen=True)
class SizePrior:
    """What a noun's object commonly measures: its shape class, its height above what it stands on and its
    footprint's long side (ranges, metres), and for a thin thing (a wall) its footprint's short side at most."""

    shape: str
    height_m: tuple[float, float]
    width_m: tuple[float, float]
    max_thickness_m: float | None = None


# Common objects with a typical size, ranges wide enough for their usual variants: a 330-500 ml drinks can is
# 66 mm across and 115-168 mm tall (food cans up to about 100 mm across); an ice-hockey puck 76 x 25 mm (a
# benchmark's toy puck is smaller, 40 mm); a mug 80 x 95 mm; a bottle 50-100 mm across, 15-35 cm tall; toy blocks
# 2-10 cm; a wall on a table a panel a few centimetres thick. Nouns that name anything from a matchbox to a crate
# ("box", "carton") or a bowl (small to serving) have no prior: their size says nothing.
NOUN_PRIORS: dict[str, SizePrior] = {
    "can": SizePrior("cylinder", (0.08, 0.20), (0.045, 0.11)),
    "tin": SizePrior("cylinder", (0.04, 0.20), (0.045, 0.12)),
    "puck": SizePrior("cylinder", (0.01, 0.05), (0.03, 0.10)),
    "cup": SizePrior("cylinder", (0.05, 0.15), (0.05, 0.13)),
    "mug": SizePrior("cylinder", (0.05, 0.15), (0.05, 0.13)),
    "glass": SizePrior("cylinder", (0.05, 0.20), (0.04, 0.12)),
    "bottle": SizePrior("cylinder", (0.10, 0.40), (0.04, 0.12)),
    "jar": SizePrior("cylinder", (0.05, 0.25), (0.04, 0.15)),
    "block": SizePrior("box", (0.01, 0.15), (0.01, 0.20)),
    "cube": SizePrior("box", (0.01, 0.15), (0.01, 0.15)),
    "brick": SizePrior("box", (0.02, 0.12), (0.05, 0.30)),
    "wall": SizePrior("box", (0.03, 0.40), (0.08, 0.60), max_thickness_m=0.06),
    "barrier": SizePrior("box", (0.03, 0.40), (0.08, 0.60), max_thickness_m=0.06),
    "ball": SizePrior("sphere", (0.02, 0.30), (0.02, 0.30)),
    "bin": SizePrior("open_box", (0.02, 0.40), (0.10, 0.80)),
    "tray": SizePrior("open_box", (0.01, 0.15), (0.10, 0.80)),
    "basket": SizePrior("open_box", (0.04, 0.40), (0.15, 0.80)),
    "crate": SizePrior("open_box", (0.08, 0.50), (0.20, 0.80)),
}


def noun_prior(name: str) -> SizePrior | None:
    """The :data:`NOUN_PRIORS` entry of the last noun in an object name that has one ("the soda can" -> can)."""
    from simpact.perception.objects import singular

    words = [singular(w) for w in name.lower().replace("-", " ").split()]
    return next((NOUN_PRIORS[w] for w in reversed(words) if w in NOUN_PRIORS), None)


def size_excess(prior: SizePrior, c: Cluster) -> float:
    """How far a cluster's size falls outside a noun's ranges: the largest factor beyond a range as a power of 2 (0
    inside every range, 1 at twice the range's bound). Heights are taken above the cluster's own support."""

    def beyond(v: float, lo: float, hi: float) -> float:
        v = max(v, 1e-4)
        return max(np.log2(max(lo, 1e-4) / v), np.log2(v / hi), 0.0)

    ex = [beyond(c.height_above_support_m, *prior.height_m), beyond(c.rect_size_m[0], *prior.width_m)]
    if prior.max_thickness_m is not None:
        ex.append(beyond(c.rect_size_m[1], 0.0, prior.max_thickness_m))
    return float(max(ex))


def similar_class(
    ref: Cluster, c: Cluster, height_ratio: float = 1.45, width_ratio: float = 1.6, circularity_step: float = 0.15
) -> bool:
    """Whether cluster ``c`` has the shape and size class of ``ref`` (height, footprint width, roundness).

    Heights and the footprint's long side survive partial occlusion by a neighbour better than areas do.
    """

    def within(a: float, b: float, r: float) -> bool:
        return max(a, b) <= r * max(min(a, b), 1e-6)

    return (
        within(c.height_m, ref.height_m, height_ratio)
        and within(c.rect_size_m[0], ref.rect_size_m[0], width_ratio)
        and abs(c.circularity - ref.circularity) <= circularity_step
    )
