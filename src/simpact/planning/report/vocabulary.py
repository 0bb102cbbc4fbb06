"""The optimizer's actions in the paper's vocabulary, the sample an optimized plan came from, and what it changed.

The optimizer answers in ``move(delta_x, delta_y, delta_z, delta_roll, delta_pitch, delta_yaw)`` and
``gripper_control(width)``; the sampler in PUSH, LIFT, DESCEND, GRASP, RELEASE, ROTATE and MOVE
(``simpact.actions.primitives``). A move is read as the paper's action it equals: only +z is LIFT, only -z is
DESCEND (by |delta_z|, as the sampler writes it), only x and y is PUSH (a horizontal move), only yaw is ROTATE; a
width of 0.1 m is RELEASE, any other width GRASP(width). A move with roll or pitch has no paper
equivalent and keeps the optimizer's word.

The run directory does not record which sample an optimized plan started from (the optimizer sees every rollout),
so the parent is the earlier proposal whose waypoints lie closest (mean distance of the gripper positions, plus the
width difference, waypoint by waypoint). Beside its parent, an optimized action is worded like the parent's action
whenever those words say the same (``express``), so only what the optimizer changed shows as a difference.
"""

from __future__ import annotations

import difflib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from simpact.core.types import GRIPPER_MAX_WIDTH_M
from simpact.planning.report.rundata import StepView

_EPS_M = 1e-4
_EPS_RAD = 1e-3
_SAME_M = 1e-3  # parameters closer than this (1 mm; 1 mrad) are kept: the optimizer did not change them
_UNEQUAL_LENGTH_PENALTY_M = 0.05


@dataclass(frozen=True)
class PaperAction:
    """One action in the paper's vocabulary; ``words`` is the optimizer's original when it was translated."""

    type: str
    params: Mapping[str, float] = field(default_factory=dict)
    reasoning: str = ""
    words: str = ""

    def text(self) -> str:
        args = ", ".join(f"{k}={v:+.3f}" for k, v in self.params.items())
        return f"{self.type}({args})"


def _num(a: Mapping[str, Any], k: str) -> float:
    v = a.get(k, 0.0)
    return float(v) if isinstance(v, (int, float)) else 0.0


def _optimizer_words(a: Mapping[str, Any]) -> str:
    args = ", ".join(
        f"{k.replace('delta_', 'd')}={float(v):+.3f}"
        for k, v in a.items()
        if k not in ("type", "reasoning")
        and isinstance(v, (int, float))
        and (k == "width" or abs(float(v)) > _EPS_M / 10)
    )
    return f"{a.get('type')}({args})"


def to_paper(a: Mapping[str, Any]) -> PaperAction:
    """``a`` (a proposal's action as JSON) in the paper's vocabulary."""
    kind = str(a.get("type", ""))
    why = str(a.get("reasoning", "") or "")
    if kind == "gripper_control":
        w = _num(a, "width")
        if w >= GRIPPER_MAX_WIDTH_M - _EPS_M:
            return PaperAction("RELEASE", {}, why, _optimizer_words(a))
        return PaperAction("GRASP", {"width": w}, why, _optimizer_words(a))
    if kind != "move":
        params = {k: float(v) for k, v in a.items() if k not in ("type", "reasoning") and isinstance(v, (int, float))}
        return PaperAction(kind, params, why)
    dx, dy, dz = (_num(a, k) for k in ("delta_x", "delta_y", "delta_z"))
    droll, dpitch, dyaw = (_num(a, k) for k in ("delta_roll", "delta_pitch", "delta_yaw"))
    words = _optimizer_words(a)
    moves_xy, moves_z = abs(dx) > _EPS_M or abs(dy) > _EPS_M, abs(dz) > _EPS_M
    if abs(droll) > _EPS_RAD or abs(dpitch) > _EPS_RAD:
        return PaperAction("move", {k: _num(a, k) for k in a if k.startswith("delta_")}, why, words)
    if abs(dyaw) > _EPS_RAD:
        if moves_xy or moves_z:
            return PaperAction(
                "MOVE+ROTATE", {"delta_x": dx, "delta_y": dy, "delta_z": dz, "delta_yaw": dyaw}, why, words
            )
        return PaperAction("ROTATE", {"delta_yaw": dyaw}, why, words)
    if moves_z and not moves_xy:
        return PaperAction("LIFT" if dz > 0 else "DESCEND", {"delta_z": abs(dz)}, why, words)
    if moves_xy and not moves_z:
        return PaperAction("PUSH", {"delta_x": dx, "delta_y": dy}, why, words)
    return PaperAction("MOVE", {"delta_x": dx, "delta_y": dy, "delta_z": dz}, why, words)


def paper_actions(actions: Sequence[Mapping[str, Any]]) -> list[PaperAction]:
    return [to_paper(a) for a in actions]


def is_translated(actions: Sequence[Mapping[str, Any]]) -> bool:
    """Whether a proposal speaks the optimizer's vocabulary (and so is shown translated)."""
    return any(a.get("type") in ("move", "gripper_control") for a in actions)


_MOTION_KEYS = ("delta_x", "delta_y", "delta_z", "delta_roll", "delta_pitch", "delta_yaw")


def effect(a: PaperAction) -> tuple[str, dict[str, float]]:
    """What an action does, whatever its words: ``("motion", deltas)`` or ``("gripper", {"width": w})``."""
    p = a.params
    if a.type == "RELEASE":
        return "gripper", {"width": GRIPPER_MAX_WIDTH_M}
    if a.type == "GRASP":
        return "gripper", {"width": p.get("width", 0.0)}
    d = dict.fromkeys(_MOTION_KEYS, 0.0)
    if a.type == "LIFT":
        d["delta_z"] = abs(p.get("delta_z", 0.0))
    elif a.type == "DESCEND":
        d["delta_z"] = -abs(p.get("delta_z", 0.0))
    else:
        d.update({k: v for k, v in p.items() if k in d})
    return "motion", d


def express(a: PaperAction, like: str) -> PaperAction | None:
    """``a`` in the words of action type ``like`` when those words say exactly the same, else None."""
    kind, d = effect(a)
    if kind == "gripper":
        w = d["width"]
        if like == "GRASP":
            return PaperAction("GRASP", {"width": w}, a.reasoning, a.words)
        if like == "RELEASE" and w >= GRIPPER_MAX_WIDTH_M - _EPS_M:
            return PaperAction("RELEASE", {}, a.reasoning, a.words)
        return None
    turns = any(abs(d[k]) > _EPS_RAD for k in ("delta_roll", "delta_pitch", "delta_yaw"))
    flat, still = abs(d["delta_z"]) <= _EPS_M, abs(d["delta_x"]) <= _EPS_M and abs(d["delta_y"]) <= _EPS_M
    xyz = {k: d[k] for k in ("delta_x", "delta_y", "delta_z")}
    ok = {
        "MOVE": not turns,
        "PUSH": not turns and flat,
        "LIFT": not turns and still and d["delta_z"] > _EPS_M,
        "DESCEND": not turns and still and d["delta_z"] < -_EPS_M,
        "ROTATE": still and flat and abs(d["delta_roll"]) <= _EPS_RAD and abs(d["delta_pitch"]) <= _EPS_RAD,
    }
    if not ok.get(like, False):
        return None
    params = {
        "MOVE": xyz,
        "PUSH": {"delta_x": d["delta_x"], "delta_y": d["delta_y"]},
        "LIFT": {"delta_z": abs(d["delta_z"])},
        "DESCEND": {"delta_z": abs(d["delta_z"])},
        "ROTATE": {"delta_yaw": d["delta_yaw"]},
    }[like]
    return PaperAction(like, params, a.reasoning, a.words)


def waypoint_distance_m(a: Sequence[Mapping[str, Any]], b: Sequence[Mapping[str, Any]]) -> float:
    """Mean over waypoints of the gripper position distance plus the width difference (metres); each waypoint
    one of the sequences has more costs a fixed 5 cm."""
    n = min(len(a), len(b))
    if n == 0:
        return float("inf")
    pa = np.array([w["position"] for w in a[:n]], float)
    pb = np.array([w["position"] for w in b[:n]], float)
    wa = np.array([float(w.get("gripper_width", 0.0)) for w in a[:n]])
    wb = np.array([float(w.get("gripper_width", 0.0)) for w in b[:n]])
    d = np.linalg.norm(pa - pb, axis=1) + np.abs(wa - wb)
    return float((d.sum() + _UNEQUAL_LENGTH_PENALTY_M * abs(len(a) - len(b))) / max(len(a), len(b)))


def parent_of(step: StepView, steps: Sequence[StepView]) -> tuple[StepView, float] | None:
    """The earlier proposal closest to ``step`` by waypoints, with that distance; None for a sampled step."""
    if step.stage not in ("optimize",) or not step.waypoints:
        return None
    earlier = [s for s in steps if s.index < step.index and s.waypoints]
    if not earlier:
        return None
    best = min(earlier, key=lambda s: (waypoint_distance_m(step.waypoints, s.waypoints), s.index))
    return best, waypoint_distance_m(step.waypoints, best.waypoints)


@dataclass(frozen=True)
class DiffRow:
    parent: PaperAction | None
    chosen: PaperAction | None
    kind: Literal["same", "changed", "added", "removed"]
    changes: Mapping[str, float] = field(default_factory=dict)  # what differs: chosen minus parent (m, rad)


def diff(parent: Sequence[PaperAction], chosen: Sequence[PaperAction]) -> list[DiffRow]:
    """Action by action, aligned on what the actions do (move or gripper): kept, changed (by how much), added or
    removed. A chosen action is worded like its parent's whenever those words say the same (a sampled
    ``MOVE(0, 0, -0.137)`` stays a MOVE beside an optimized ``move(dz=-0.137)``, not a DESCEND)."""
    rows: list[DiffRow] = []
    sm = difflib.SequenceMatcher(a=[effect(p)[0] for p in parent], b=[effect(c)[0] for c in chosen], autojunk=False)
    for _, i0, i1, j0, j1 in sm.get_opcodes():
        ps, cs = list(parent[i0:i1]), list(chosen[j0:j1])
        for k in range(max(len(ps), len(cs))):
            p = ps[k] if k < len(ps) else None
            c = cs[k] if k < len(cs) else None
            if p is None or c is None or effect(p)[0] != effect(c)[0]:
                if p is not None:
                    rows.append(DiffRow(p, None, "removed"))
                if c is not None:
                    rows.append(DiffRow(None, c, "added"))
                continue
            c = express(c, p.type) or c
            ep, ec = effect(p)[1], effect(c)[1]
            changes = {k: ec[k] - ep[k] for k in ep if abs(ec[k] - ep[k]) > _SAME_M}
            rows.append(DiffRow(p, c, "changed" if changes or c.type != p.type else "same", changes))
    return rows
