"""What the generic strategies (push, pull, pick, place, stack, upright) share: the parsed goal, which scene object
a phrase means, a top grasp from the scene context, routes around obstacles, and the final-state measures.

Everything here reads the scene context only (docs/vlm.md, "The scene context"): an object's ``position``,
``size``, ``yaw_deg`` and ``top_z``, the gripper's ``yaw_deg``, ``jaw_axis_yaw_deg`` and ``width``, an open
container's ``container``, the ``object_roles`` perception gave; the goal only as the instruction states it
(:mod:`simpact.offline.grammar`).
"""

from __future__ import annotations

import heapq
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from simpact.errors import SimpactError
from simpact.offline import gates, grammar
from simpact.offline.plan import SceneView, wrap
from simpact.offline.strategies.base import OfflineTask, final_gripper, half_extent_along

ROUND_SHAPES = ("cylinder", "sphere", "bowl")


def goal_of(instruction: str, form: str | Sequence[str]) -> grammar.Goal:
    g = grammar.parse(instruction)
    forms = (form,) if isinstance(form, str) else tuple(form)
    if g is None or g.form not in forms:
        raise SimpactError(f"the offline backend's {'/'.join(forms)} strategy cannot read {instruction!r}")
    return g


class GenericTask(OfflineTask):
    """A strategy matched by the grammar's form rather than a pattern of its own."""

    forms: tuple[str, ...] = ()

    def matches(self, instruction: str) -> bool:
        g = grammar.parse(instruction or "")
        return g is not None and g.form in self.forms

    def goal(self, instruction: str) -> grammar.Goal:
        return goal_of(instruction, self.forms)


# ---- which object a phrase means --------------------------------------------------------------------------------
def _tokens(text: str) -> list[str]:
    return [t for t in re.findall(r"[a-z]+", text.lower()) if t not in ("the", "a", "an", "and", "of")]


def _match_score(phrase: str, name: str) -> int:
    nt = _tokens(name)
    return sum(1 for t in _tokens(phrase) if any(t == x or (len(x) > 2 and (t in x or x in t)) for x in nt))


def resolve(
    view: SceneView, phrase: grammar.ObjectPhrase, *, role: str | None = None, exclude: Sequence[str] = ()
) -> str:
    """The scene object ``phrase`` names: the best match of its head among the object names (which come from the
    stand-in's own Q1 answer), perception's role breaking ties, the phrase's spatial qualifier (between, next to,
    on, in, left of, ...) choosing among look-alikes; a clear error when nothing matches."""
    cands = [n for n in view.objects if n not in exclude and view.objects[n].get("kind", "rigid") == "rigid"]
    scores = {n: _match_score(phrase.head, n) for n in cands}
    best = max(scores.values(), default=0)
    if best <= 0:
        by_role = [n for n in cands if role is not None and view.roles.get(n) == role]
        if len(by_role) == 1:
            return by_role[0]
        raise SimpactError(
            f"the offline backend cannot tell which object is '{phrase.text}' among {sorted(view.objects)}; "
            "name it in the scene (object_roles) or use a VLM backend (e.g. --vlm gemini:MODEL)"
        )
    top = [n for n in cands if scores[n] == best]
    if len(top) > 1 and phrase.qualifier and phrase.references:
        top = [_qualified(view, top, phrase, exclude)]
    if len(top) > 1 and role is not None:
        top = [n for n in top if view.roles.get(n) == role] or top
    return top[0]


def _qualified(view: SceneView, cands: list[str], phrase: grammar.ObjectPhrase, exclude: Sequence[str]) -> str:
    """Among look-alike candidates, the one the spatial qualifier picks (the first when the references are not in
    the scene)."""
    refs = []
    for r in phrase.references:
        others = [n for n in view.objects if n not in cands and n not in exclude]
        scored = sorted(others, key=lambda n: -_match_score(r, n))
        if scored and _match_score(r, scored[0]) > 0:
            refs.append(view.pos(scored[0])[:2])
    if not refs:
        return cands[0]
    q = phrase.qualifier or ""
    ref = np.mean(refs, axis=0)

    def xy(n: str) -> np.ndarray:
        return view.pos(n)[:2]

    if q in ("left of", "to the left of"):
        return max(cands, key=lambda n: xy(n)[1] - ref[1])
    if q in ("right of", "to the right of"):
        return min(cands, key=lambda n: xy(n)[1] - ref[1])
    if q == "in front of":
        return min(cands, key=lambda n: xy(n)[0] - ref[0])
    if q == "behind":
        return max(cands, key=lambda n: xy(n)[0] - ref[0])
    # between (the references' midpoint), next to, near, beside, on, in, at, from: the nearest
    return min(cands, key=lambda n: float(np.linalg.norm(xy(n) - ref)))


# ---- grasping from above ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TopGrasp:
    """A top-down grasp: the TCP yaw (rad), the object's width between the jaws, the opening before closing."""

    yaw: float
    turn_deg: float
    extent_m: float
    open_m: float


def top_grasp(view: SceneView, name: str, open_extra_m: float) -> TopGrasp:
    """Jaws across the object: a round object keeps the gripper's yaw (no turn); a box turns by the smaller of the
    turns that close the jaws across its x or its y size (``yaw_deg - jaw_axis_yaw_deg`` reduced to [-90, 90],
    and 90 degrees more), preferring a side the opening can take."""
    o = view.objects[name]
    g = view.raw["gripper"]
    jaw_deg = float(g.get("jaw_axis_yaw_deg", math.degrees(view.gripper_yaw) + 90.0))
    size = view.size(name)
    if o.get("shape") in ROUND_SHAPES:
        ext = float(o.get("extent_along_jaw_axis", size[0]))
        return TopGrasp(view.gripper_yaw, 0.0, ext, min(ext + open_extra_m, gates.GRIPPER_MAX_OPEN_M))
    obj_deg = float(o.get("yaw_deg", math.degrees(view.yaw(name))))
    options = []
    for axis_deg, ext in ((obj_deg, size[0]), (obj_deg + 90.0, size[1])):
        turn = (axis_deg - jaw_deg + 90.0) % 180.0 - 90.0
        fits = ext + open_extra_m <= gates.GRIPPER_MAX_OPEN_M
        options.append((not fits, abs(turn), turn, float(ext)))
    _, _, turn, ext = min(options)
    return TopGrasp(
        wrap(view.gripper_yaw + math.radians(turn)), turn, ext, min(ext + open_extra_m, gates.GRIPPER_MAX_OPEN_M)
    )


PALM_CLEARANCE_M = 0.01  # the palm stays this far above the top of what the jaws close on


def grasp_z(view: SceneView, name: str, depth_frac: float) -> float:
    """The TCP height of a top grasp ``depth_frac`` of the object's height below its top, the fingertips at
    least a table clearance above the table and, for an object taller than the fingers, the palm (its height
    above the TCP is in the request's tool context) clear of its top: the jaws then close as deep as they reach."""
    top = view.top_z(name)
    h = top - (view.pos(name)[2] - view.size(name)[2] / 2)
    z = top - depth_frac * max(h, 0.0)
    palm = (view.raw["gripper"].get("tool") or {}).get("palm") or {}
    if "bottom_above_tcp" in palm:
        z = max(z, top - float(palm["bottom_above_tcp"]) + PALM_CLEARANCE_M)
    return float(max(z, gates.FINGERTIP_REACH_M + gates.TABLE_CLEARANCE_M))


# ---- routes on the table ----------------------------------------------------------------------------------------
def _footprint(view: SceneView, name: str, inflate: float) -> tuple[np.ndarray, float, np.ndarray]:
    c = view.pos(name)[:2]
    half = view.size(name)[:2] / 2 + inflate
    return c, view.yaw(name), half


def _segment_hits(a: np.ndarray, b: np.ndarray, box: tuple[np.ndarray, float, np.ndarray]) -> bool:
    """Whether segment a-b crosses a rotated rectangle (centre, yaw, half sizes): Liang-Barsky in its frame."""
    c, yaw, half = box
    R = np.array([[math.cos(yaw), math.sin(yaw)], [-math.sin(yaw), math.cos(yaw)]])
    p, d = R @ (a - c), R @ (b - a)
    t0, t1 = 0.0, 1.0
    for i in range(2):
        for s in (-1.0, 1.0):
            num, den = half[i] - s * p[i], s * d[i]
            if abs(den) < 1e-12:
                if num < 0:
                    return False
            elif den > 0:
                t1 = min(t1, num / den)
            else:
                t0 = max(t0, num / den)
            if t0 > t1:
                return False
    return True


def route(view: SceneView, start, goal, clearance: float, exclude: Sequence[str]) -> list[np.ndarray]:
    """The shortest path on the table from ``start`` to ``goal`` (xy) that keeps ``clearance`` from every other
    rigid object's footprint: straight when nothing is in the way, else via their (inflated) corners."""
    a, b = np.asarray(start, float)[:2], np.asarray(goal, float)[:2]
    obstacles = [
        _footprint(view, n, clearance)
        for n in view.objects
        if n not in exclude and view.objects[n].get("kind", "rigid") == "rigid"
    ]
    if not any(_segment_hits(a, b, o) for o in obstacles):
        return [b]
    nodes = [a, b]
    for c, yaw, half in obstacles:
        R = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
        for sx in (-1, 1):
            for sy in (-1, 1):
                nodes.append(c + R @ (np.array([sx, sy]) * (half + 0.005)))

    def free(i: int, j: int) -> bool:
        return not any(_segment_hits(nodes[i], nodes[j], o) for o in obstacles)

    dist, prev, heap = {0: 0.0}, {}, [(0.0, 0)]
    while heap:
        d, i = heapq.heappop(heap)
        if i == 1:
            break
        if d > dist.get(i, math.inf):
            continue
        for j in range(len(nodes)):
            if j != i and free(i, j):
                nd = d + float(np.linalg.norm(nodes[j] - nodes[i]))
                if nd < dist.get(j, math.inf):
                    dist[j], prev[j] = nd, i
                    heapq.heappush(heap, (nd, j))
    if 1 not in prev:
        return [b]  # boxed in: straight, and simulation will tell
    path, k = [], 1
    while k != 0:
        path.append(nodes[k])
        k = prev[k]
    return path[::-1]


# ---- measures on a final state ----------------------------------------------------------------------------------
def goal_gate(entry: Mapping[str, Any], tolerance_m: float) -> float:
    """How close to the goal counts as done: the stated tolerance for a real outcome (the judge of an executed
    plan), ``GOAL_MARGIN_FRAC`` of it for a simulated one (a margin for the sim-to-world gap)."""
    return tolerance_m if entry.get("source") == "real" else gates.GOAL_MARGIN_FRAC * tolerance_m


def snapshots(entry: Mapping[str, Any]) -> list[Mapping[str, Any]]:
    return list((entry.get("context") or {}).get("snapshots") or [])


def bottom_z(size, q_wxyz, position) -> float:
    from simpact.core import geometry as geo

    R = geo.quat_to_matrix(np.asarray(q_wxyz, float))
    return float(np.asarray(position, float)[2] - (np.abs(R) @ (np.asarray(size, float) / 2))[2])


def seen_lifted(view: SceneView, o: Mapping[str, Any], name: str) -> tuple[np.ndarray, np.ndarray]:
    """An object's centre and size in a final snapshot. A real outcome is perceived anew, and perception fits a
    box from the table up to what it sees, so an object held in the air comes back as a column standing on the
    table, taller than the object was (by more than ``COLUMN_EXCESS_M``): then its top is what was seen, and its
    size the scene context's."""
    pos = np.asarray(o["position"], float)
    size = np.asarray(o.get("size", view.size(name)), float)
    known = view.size(name)
    if "size" in o and size[2] > known[2] + gates.COLUMN_EXCESS_M:
        top = pos[2] + size[2] / 2
        return np.array([pos[0], pos[1], top - known[2] / 2]), known
    return pos, size


def seen_under(view: SceneView, o: Mapping[str, Any], name: str) -> tuple[np.ndarray, np.ndarray, Any]:
    """A support's centre, size and orientation in a final snapshot. Perceived anew with something placed on it,
    a support is partly hidden and comes back smaller than it is (a sliver of its side): then it is taken where
    the scene context had it, unmoved, as supports are not what a plan moves."""
    size = np.asarray(o.get("size", view.size(name)), float)
    known = view.size(name)
    if "size" in o and float(np.min(size[:2] / np.maximum(known[:2], 1e-6))) < 0.75:
        return view.pos(name), known, view.objects[name].get("orientation", (1.0, 0.0, 0.0, 0.0))
    return np.asarray(o["position"], float), size, o.get("orientation", (1.0, 0.0, 0.0, 0.0))


def in_hand(entry: Mapping[str, Any], position, size) -> bool:
    """The gripper ends closed on the object: not fully open, its TCP within the object's reach."""
    g = final_gripper(entry)
    tcp = np.asarray(g.get("position", (np.inf,) * 3), float)
    reach = float(np.linalg.norm(np.asarray(size, float)) / 2) + gates.FINGERTIP_REACH_M + 0.01
    return bool(float(g.get("width", 0.1)) < gates.RELEASED_WIDTH_M + 0.03 and np.linalg.norm(tcp - position) <= reach)


def pusher_half_depth(direction_xy, yaw: float) -> float:
    """How far the closed jaws reach ahead of the TCP along a table direction, for a TCP at ``yaw``: the fingers'
    half width across the jaw axis, their thickness along it (the tool's geometry)."""
    return half_extent_along(
        (2 * gates.FINGER_HALF_DEPTH_M, 2 * gates.FINGER_THICKNESS_M), yaw, np.asarray(direction_xy, float)
    )
