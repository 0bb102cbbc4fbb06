"""Segmentation the VLM grounds: each named object's 2-D box and one point on it, and the masks they select.

Colour words and shape cues assign most objects (``segment.assign``); they cannot decide a rigid object named
without a colour ("the alphabet soup"), nor which of two alike objects is meant ("the black bowl between the plate
and the ramekin"). Then the ``locate`` question asks the VLM for each object's box, ``[ymin, xmin, ymax, xmax]``,
and one point on it, ``[y, x]``, both as integers from 0 to 1000 over the image's height and width (Gemini's
convention; GPT and Claude models follow it when told), with the regions the depth segmenter found listed as hints.
An object's mask is the cluster under its point and the clusters that lie mostly inside its box and touch it in
3-D, so a printed label, wood grain or a two-tone object stays one object, and a cluster that two objects' boxes
share is cut between them pixel by pixel.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from pydantic import Field, ValidationError, model_validator
from scipy import ndimage
from scipy.spatial import cKDTree

from simpact.core.observation import Observation
from simpact.core.types import Frozen
from simpact.errors import VLMError
from simpact.perception.objects import ObjectQuery
from simpact.perception.segment.clusters import Cluster, SegmenterConfig, TableScene
from simpact.perception.segment.colour import (
    COLOUR_WORDS,
    STANDARD_COLOURS,
    colour_distance,
    name_colour,
    named_colour_distance,
    rgb_to_lab,
)
from simpact.perception.segment.priors import similar_class
from simpact.vlm.protocol import VLMBackend, VLMRequest

SCALE = 1000  # box and point coordinates are 0..SCALE over the image's height (y) and width (x)
INSIDE_FRACTION = 0.8  # a cluster with this share of its pixels inside an object's box may join it
TOUCH_M = 0.015  # ... if it comes this close (3-D) to the object's other clusters


class LocatedObject(Frozen):
    """One object's box ``[ymin, xmin, ymax, xmax]`` and a point ``[y, x]`` on it, 0..1000 over the image."""

    name: str = Field(min_length=1, max_length=60)
    box_2d: tuple[int, int, int, int]
    point: tuple[int, int]

    @model_validator(mode="after")
    def _inside_the_image(self) -> LocatedObject:
        y0, x0, y1, x1 = self.box_2d
        if not (0 <= y0 < y1 <= SCALE and 0 <= x0 < x1 <= SCALE):
            raise ValueError(
                f"box_2d {list(self.box_2d)} of {self.name!r} must be [ymin, xmin, ymax, xmax] with 0 <= min < max "
                f"<= {SCALE} (normalized to {SCALE} over the image's height and width)"
            )
        py, px = self.point
        if not (y0 <= py <= y1 and x0 <= px <= x1):
            raise ValueError(
                f"point {list(self.point)} of {self.name!r} must lie inside its box_2d {list(self.box_2d)}"
            )
        return self


class LocateAnswer(Frozen):
    """The strict reply schema of the ``locate`` question."""

    objects: list[LocatedObject] = Field(min_length=1, max_length=8)


def colour_name(lab: np.ndarray) -> str:
    """The colour word whose standard shades lie nearest a Lab colour ("red", "grey", ...)."""
    best, name = np.inf, "grey"
    for word, shades in COLOUR_WORDS.items():
        if word in ("gray", "coffee"):
            continue
        ref = rgb_to_lab(np.array([STANDARD_COLOURS[s] for s in shades], float) / 255.0)
        d = float(np.min(colour_distance(ref, lab)))
        if d < best:
            best, name = d, word
    return name


def pixel_box(pixels: np.ndarray, width: int, height: int) -> tuple[int, int, int, int]:
    """The normalized ``[ymin, xmin, ymax, xmax]`` of flat pixel indices in a ``width`` x ``height`` image."""
    v, u = np.divmod(np.asarray(pixels, np.int64), width)
    return (
        int(SCALE * v.min() / height),
        int(SCALE * u.min() / width),
        int(np.ceil(SCALE * (v.max() + 1) / height)),
        int(np.ceil(SCALE * (u.max() + 1) / width)),
    )


def candidates(
    ts: TableScene, observation: Observation, amap: dict[str, tuple[int, ...]] | None = None
) -> list[dict[str, Any]]:
    """The regions the depth segmenter found, as the locate question lists them: box, colour, size, height, and
    the object colour and shape gave it to (``guess``), if any."""
    H, W = observation.depth_m.shape
    guess = {j: n for n, v in (amap or {}).items() for j in v}
    out = []
    for c in ts.clusters:
        if c.scatter or len(c.pixel_index) < 20:
            continue
        out.append(
            {
                "region": c.index,
                "box_2d": list(pixel_box(c.pixel_index, W, H)),
                "colour": colour_name(c.lab),
                "footprint_cm": [round(c.rect_size_m[0] * 100, 1), round(c.rect_size_m[1] * 100, 1)],
                "height_cm": round(c.height_above_support_m * 100, 1),
                "top_z_m": round(c.height_m, 3),
                **({"guess": guess[c.index]} if c.index in guess else {}),
            }
        )
    return out


def locate_request(observation: Observation, queries: Sequence[ObjectQuery], regions: list[dict]) -> VLMRequest:
    """The ``locate`` question for ``queries`` (their names), with the segmenter's regions as hints."""
    import json

    names = [q.name for q in queries]
    text = (
        f"Instruction: '{observation.instruction}'.\n"
        f"Find each of these objects in the image: {', '.join(repr(n) for n in names)}. For each, give its "
        f"bounding box as box_2d = [ymin, xmin, ymax, xmax] and one point on the object itself (not on what is "
        f"behind it) as point = [y, x], both as integers from 0 to {SCALE}: y from the image's top (0) to its "
        f"bottom ({SCALE}), x from its left (0) to its right ({SCALE}). Where the instruction singles an object out "
        "by its place (next to, between, on, in), box that one. The depth segmenter found these regions above the "
        "surface the objects stand on (in the same coordinates; a labelled or two-tone object may be several "
        "regions, and two touching objects of one colour one region; 'guess' is the object colour and shape "
        f"alone would give a region to, which may be wrong):\n{json.dumps(regions)}"
    )
    return VLMRequest(
        role="locate",
        system="You locate objects in an image for a robot: answer with boxes and points in the stated coordinates.",
        text=text,
        images=(observation.rgb,),
        image_names=("fig_0.png",),
        schema=LocateAnswer,
        context={
            "instruction": observation.instruction,
            "objects": names,
            "regions": regions,
            "image_size": [observation.depth_m.shape[1], observation.depth_m.shape[0]],
        },
    )


def colour_words(name: str) -> set[str]:
    """The colour words in an object's name."""
    return {w for w in name.lower().replace("-", " ").split() if w in COLOUR_WORDS}


def needs_grounding(
    queries: Sequence[ObjectQuery], ts: TableScene, amap: dict[str, tuple[int, ...]], cfg: SegmenterConfig
) -> list[str]:
    """The rigid, singular queries colour and shape cannot decide: named with no colour word, or with the colour
    word of another one, or missing while their colour is in view, or whose cluster has a twin (another cluster
    of the colour and the same size class) when no plural group takes the others ("the black bowl next to the
    plate" among two black bowls)."""
    plural_refs = {q.similar_to or "" for q in queries if q.plural}
    manipulated = next((q.name for q in queries if q.role == "manipulated" and not q.plural), None)
    by_index = {c.index: c for c in ts.clusters}
    singular = [q for q in queries if q.kind == "rigid" and not q.plural]
    words = {q.name: colour_words(q.name) for q in singular}
    out = []
    for q in singular:
        colour = name_colour(q.name)
        if colour is None:
            out.append(q.name)
            continue
        if any(o.name != q.name and words[o.name] & words[q.name] for o in singular):
            out.append(q.name)  # "the left red block" and "the right red block": one colour cannot tell them apart
            continue
        if q.name not in amap:
            if any(named_colour_distance(colour, c.lab) <= cfg.max_named_colour_distance for c in ts.clusters):
                out.append(q.name)  # its colour is there, in a cluster another object took or a merged one
            continue
        if q.name in plural_refs or ("" in plural_refs and q.name == manipulated):
            continue
        mine = by_index[amap[q.name][0]]
        twins = [
            c
            for c in ts.clusters
            if c.index != mine.index
            and not c.scatter
            and named_colour_distance(colour, c.lab) <= cfg.max_named_colour_distance
            and colour_distance(mine.lab, c.lab) < cfg.absorb_colour  # alike, not merely within the name's range
            and similar_class(mine, c, cfg.group_height_ratio, cfg.group_width_ratio, cfg.group_circularity_step)
        ]
        if twins:
            out.append(q.name)
    return out


class Grounder:
    """The ``locate`` question as ``TabletopSegmenter``'s hook: when :func:`needs_grounding` names a query (or
    with ``always``), ask ``vlm`` for every rigid singular one (the offline stand-in without one, or when its reply is
    unusable) and return their masks. ``asked`` keeps the last request, ``source`` where its answer came from."""

    def __init__(self, vlm: VLMBackend | None = None, config: SegmenterConfig | None = None, always: bool = False):
        self.vlm, self.config, self.always = vlm, config or SegmenterConfig(), always
        self.asked: VLMRequest | None = None
        self.source = ""

    def __call__(
        self, observation: Observation, ts: TableScene, queries: Sequence[ObjectQuery], amap: dict[str, tuple[int, ...]]
    ) -> dict[str, np.ndarray]:
        every = [q.name for q in queries if q.kind == "rigid" and not q.plural]
        # Once one object needs the question, it is asked for all: the call is made anyway, and an object colour
        # seemed to decide may have taken the wrong region (a white plate merged with the bowl beside it, its
        # name then given to the white arm)
        names = every if self.always or needs_grounding(queries, ts, amap, self.config) else []
        regions = candidates(ts, observation, amap)
        if not names or not regions:
            return {}
        req = locate_request(observation, [q for q in queries if q.name in names], regions)
        self.asked = req
        answer, self.source = self._ask(req)
        return ground(ts, observation, answer, names)

    def _ask(self, req: VLMRequest) -> tuple[LocateAnswer, str]:
        from simpact.perception.physics import fallback_answer

        if self.vlm is not None:
            try:
                reply = self.vlm.complete(req)
                if isinstance(reply.parsed, LocateAnswer):
                    return reply.parsed, "vlm"
                return LocateAnswer.model_validate_json(reply.text), "vlm"
            except (VLMError, ValidationError, ValueError) as exc:
                answer = fallback_answer(req, LocateAnswer)
                return answer, f"offline-fallback: {type(exc).__name__}"  # type: ignore[return-value]
        return fallback_answer(req, LocateAnswer), "offline"  # type: ignore[return-value]


def _box_mask(box: Sequence[int], width: int, height: int) -> np.ndarray:
    y0, x0, y1, x1 = box
    m = np.zeros((height, width), bool)
    m[
        int(y0 * height / SCALE) : int(np.ceil(y1 * height / SCALE)),
        int(x0 * width / SCALE) : int(np.ceil(x1 * width / SCALE)),
    ] = True
    return m.ravel()


def _split(c: Cluster, sharers: Sequence[str], boxes: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """One cluster two objects' boxes share (two touching objects of one colour), cut between them: each object
    starts from the pixels inside its box alone, then k-means on the footprint (x, y) moves the cut to where the
    points divide (boxes of touching objects overlap in the image, and their overlap is not the seam)."""
    inside = np.array([boxes[n][c.pixel_index] for n in sharers])  # (S, N)
    only = inside & (inside.sum(0) == 1)
    xy = c.points_world[:, :2]
    seeded = [i for i in range(len(sharers)) if only[i].any()]
    if len(seeded) < len(sharers):  # a box wholly inside another's: each keeps the pixels of its box alone
        return {n: c.pixel_index[only[i]] for i, n in enumerate(sharers)}
    centres = np.array([xy[only[i]].mean(0) for i in range(len(sharers))])
    owner = np.zeros(len(xy), np.int64)
    for _ in range(10):
        owner = np.argmin(((xy[:, None, :] - centres[None]) ** 2).sum(-1), axis=1)
        new = np.array([xy[owner == i].mean(0) if (owner == i).any() else centres[i] for i in range(len(sharers))])
        if np.allclose(new, centres, atol=1e-5):
            break
        centres = new
    return {n: c.pixel_index[owner == i] for i, n in enumerate(sharers)}


def ground(
    ts: TableScene, observation: Observation, answer: LocateAnswer, names: Sequence[str]
) -> dict[str, np.ndarray]:
    """Each named object's mask (flat, (H*W,) bool) from its box and point (see the module docstring); an object
    whose box holds no cluster is left out."""
    H, W = observation.depth_m.shape
    located = {o.name: o for o in answer.objects if o.name in names}
    clusters: list[Cluster] = [c for c in ts.clusters if not c.scatter]
    boxes = {n: _box_mask(o.box_2d, W, H) for n, o in located.items()}
    inside = {
        n: np.array([b[c.pixel_index].mean() if len(c.pixel_index) else 0.0 for c in clusters])
        for n, b in boxes.items()
    }
    owner = np.full(H * W, -1, np.int64)
    for j, c in enumerate(clusters):
        owner[c.pixel_index] = j
    chosen: dict[str, set[int]] = {}
    for n, o in located.items():
        py = min(int(o.point[0] * H / SCALE), H - 1)
        px = min(int(o.point[1] * W / SCALE), W - 1)
        seed = int(owner[py * W + px])
        if seed < 0:  # the point fell on a gap: the nearest cluster pixel inside the box
            cand = [j for j in range(len(clusters)) if inside[n][j] > 0]
            if not cand:
                continue
            v, u = np.divmod(np.concatenate([clusters[j].pixel_index for j in cand]), W)
            k = int(np.argmin((v - py) ** 2 + (u - px) ** 2))
            seed = int(owner[v[k] * W + u[k]])
        members = {seed}
        grown = True
        while grown:
            grown = False
            tree = cKDTree(np.vstack([clusters[j].points_world for j in members]))
            for j, c in enumerate(clusters):
                if j in members or inside[n][j] < INSIDE_FRACTION:
                    continue
                if float(tree.query(c.points_world, k=1)[0].min()) < TOUCH_M:
                    members.add(j)
                    grown = True
        chosen[n] = members
    masks = {n: np.zeros(H * W, bool) for n in chosen}
    for j, c in enumerate(clusters):
        sharers = [n for n, mk in chosen.items() if j in mk]
        if len(sharers) == 1:
            masks[sharers[0]][c.pixel_index] = True
        elif sharers:
            for n, px in _split(c, sharers, boxes).items():
                masks[n][px] = True
    for n, m in masks.items():
        # Depth noise lifts specks of what the object stands on past the height cut; where they share its
        # colour (wood on wood) they join its cluster, scattered single pixels round its foot.
        clean = ndimage.binary_opening(m.reshape(H, W), np.ones((3, 3), bool)).ravel()
        masks[n] = clean if clean.sum() >= 0.5 * m.sum() else m
    return masks
