"""The offline stand-in's answers to the perception questions about the image: ``locate`` (each named object's
box and a point on it) and ``support`` (which surface the objects stand on).

Only what the prompt carries is used: the regions the depth segmenter listed (box, colour word, footprint,
height and its own guess) and the surfaces with their heights. A name takes the region guessed for it, else one
chosen by its colour word, then by whether its proportions suit the name's noun (tall for a bottle or a can, flat
for a plate or a bowl), then by its size; each region goes to one name, and the box grows over the free regions
touching it in the image (a can's label and lid). It is a heuristic, not a VLM: it cannot read a label ("the
alphabet soup" among other cans), which is what the question is for.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

TALL_WORDS = ("bottle", "can", "jar", "cup", "mug", "glass", "soup", "sauce", "ketchup", "dressing", "milk", "juice")
FLAT_WORDS = ("plate", "bowl", "tray", "dish", "ramekin", "pan", "lid", "mat", "stove", "saucer")
COLOURS = (
    "red", "green", "blue", "yellow", "orange", "purple", "pink", "brown", "black", "white", "grey", "gray", "cyan",
    "magenta",
)  # fmt: skip


def _colour_word(name: str) -> str | None:
    words = name.lower().replace("-", " ").split()
    found = next((w for w in words if w in COLOURS), None)
    return "grey" if found == "gray" else found


def _cost(name: str, region: Mapping[str, Any]) -> float:
    colour = _colour_word(name)
    cost = 0.0
    if colour is not None and str(region.get("colour", "")) != colour:
        cost += 2.0
    fp = list(region.get("footprint_cm") or [1.0, 1.0])
    width, height = max(float(fp[0]), 0.1), float(region.get("height_cm", 0.0))
    words = name.lower()
    if any(w in words for w in TALL_WORDS) and height < 0.9 * width:
        cost += 1.0
    if any(w in words for w in FLAT_WORDS) and height > 0.8 * width:
        cost += 1.0
    return cost - 1e-3 * width * max(height, 0.1)  # the larger region among equals


def _stacked(a: Sequence[int], b: Sequence[int], margin: int = 5) -> bool:
    """Whether box ``b`` lies above or below box ``a`` in the image, touching it, and no wider: a part of the same
    upright object (not the bin it stands in)."""
    if not (a[0] <= b[2] + margin and b[0] <= a[2] + margin):
        return False
    across = min(a[3], b[3]) - max(a[1], b[1])
    return across >= 0.7 * (b[3] - b[1]) and (b[3] - b[1]) <= 1.3 * (a[3] - a[1])


def _grown(k: int, regions: list[Mapping[str, Any]], free: set[int]) -> list[int]:
    """Region ``k``'s box grown by the free regions stacked on it (``_stacked``), repeatedly: the parts of a
    labelled object (its lid, its label, its shaded foot) are listed as regions one above another."""
    box = [int(v) for v in regions[k]["box_2d"]]
    grown = True
    while grown:
        grown = False
        for j in sorted(free):
            b = [int(v) for v in regions[j]["box_2d"]]
            if _stacked(box, b):
                box = [min(box[0], b[0]), min(box[1], b[1]), max(box[2], b[2]), max(box[3], b[3])]
                free.discard(j)
                grown = True
    return box


def locate_answer(ctx: Mapping[str, Any]) -> dict[str, Any]:
    """The ``locate`` reply for ``ctx['objects']`` from ``ctx['regions']`` (see the module docstring): each name
    takes the region the segmenter guessed for it, else the best free region by :func:`_cost`; its box then
    takes in the free regions overlapping it."""
    names: Sequence[str] = list(ctx.get("objects") or [])
    regions: list[Mapping[str, Any]] = [r for r in (ctx.get("regions") or []) if r.get("box_2d")]
    others = {k for k, r in enumerate(regions) if r.get("guess") and r["guess"] not in names}  # decided objects'
    taken_r: set[int] = set(others)
    chosen: dict[int, int] = {}
    for i, n in enumerate(names):
        k = next((k for k, r in enumerate(regions) if r.get("guess") == n and k not in taken_r), None)
        if k is not None:
            chosen[i] = k
            taken_r.add(k)
    pairs = sorted((_cost(n, r), i, k) for i, n in enumerate(names) for k, r in enumerate(regions) if i not in chosen)
    for _, i, k in pairs:
        if i in chosen or k in taken_r:
            continue
        chosen[i] = k
        taken_r.add(k)
    free = set(range(len(regions))) - taken_r
    objects = []
    for i in sorted(chosen):
        y0, x0, y1, x1 = _grown(chosen[i], regions, free)
        objects.append({"name": names[i], "box_2d": [y0, x0, y1, x1], "point": [(y0 + y1) // 2, (x0 + x1) // 2]})
    if not objects:  # nothing to go by: the whole image, so that the reply still fits the schema
        objects = [{"name": n, "box_2d": [0, 0, 1000, 1000], "point": [500, 500]} for n in names[:1] or ["object"]]
    return {"objects": objects}


def support_answer(ctx: Mapping[str, Any]) -> dict[str, Any]:
    """The ``support`` reply: the listed surface with the most points standing on it."""
    listed = list(ctx.get("surfaces") or [])
    if not listed:
        return {"surface": int(ctx.get("default", 0)), "reasoning": "no surfaces listed"}
    best = max(listed, key=lambda s: (int(s.get("points_above_in_workspace", 0)), float(s.get("share_of_view", 0))))
    return {"surface": int(best["surface"]), "reasoning": "the surface with the most points standing on it"}
