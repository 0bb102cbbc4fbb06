"""A rollout's outcome as columns a reader compares across proposals: where each object ended and how much it
tilted, how far apart the two key rigid objects ended, and the shape measures of deformables (a rope's opening ratio and
U test, a footprint's side ratio; ``simpact.sim.measures``, as the lab's checks use them)."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from simpact.planning.report.rundata import ObjectState

State = Mapping[str, ObjectState]
MAX_OBJECTS = 4  # objects given columns in the summary table (the plots show them all)


@dataclass(frozen=True)
class Column:
    header: str
    cell: Callable[[State], str]  # "" where the state lacks what the column measures
    nowrap: bool = False  # a coordinate triple reads on one line


def _pos(name: str) -> Callable[[State], str]:
    def cell(s: State) -> str:
        o = s.get(name)
        return "" if o is None else "(" + ", ".join(f"{100 * v:.1f}" for v in o.position_m) + ")"

    return cell


def _tilt(name: str) -> Callable[[State], str]:
    def cell(s: State) -> str:
        o = s.get(name)
        return "" if o is None or o.tilt_deg is None else f"{o.tilt_deg:.1f}"

    return cell


def _apart(a: str, b: str) -> Callable[[State], str]:
    def cell(s: State) -> str:
        if a not in s or b not in s:
            return ""
        return f"{100 * float(np.linalg.norm(np.subtract(s[a].position_m[:2], s[b].position_m[:2]))):.1f}"

    return cell


def _rope(name: str) -> Callable[[State], str]:
    def cell(s: State) -> str:
        from simpact.sim.measures.rope import rope_metrics

        o = s.get(name)
        if o is None or len(o.centerline_m) < 2:
            return ""
        m = rope_metrics(np.asarray(o.centerline_m))
        ratio = "straight" if math.isinf(m["ratio"]) else f"{m['ratio']:.2f}"
        return f"{ratio} ({'a U' if m['is_u'] else 'not a U'})"

    return cell


def _footprint(name: str) -> Callable[[State], str]:
    def cell(s: State) -> str:
        from simpact.sim.measures.particles import dough_side_ratio

        o = s.get(name)
        if o is None or len(o.keypoints_m) < 3:
            return ""
        try:
            m = dough_side_ratio(np.asarray(o.keypoints_m))
        except ValueError:
            return ""
        return f"{100 * m['b_m']:.1f} x {100 * m['a_m']:.1f} cm, ratio {m['ratio']:.2f}"

    return cell


def columns(names: Sequence[str], states: Sequence[State]) -> list[Column]:
    """The columns for objects ``names`` (the first ``MAX_OBJECTS``), chosen from what ``states`` hold."""
    names = list(names)[:MAX_OBJECTS]
    seen = {n: [s[n] for s in states if n in s] for n in names}
    out: list[Column] = []
    rigid = []
    for n in names:
        obs = seen[n]
        if not obs:
            continue
        out.append(Column(f"{n} (x, y, z) cm", _pos(n), nowrap=True))
        if any(o.tilt_deg is not None for o in obs):
            rigid.append(n)
            out.append(Column(f"{n} tilt (deg)", _tilt(n)))
        if any(len(o.centerline_m) >= 2 for o in obs):
            out.append(Column(f"{n} opening width / depth", _rope(n)))
        elif any(len(o.keypoints_m) >= 3 for o in obs):
            out.append(Column(f"{n} footprint", _footprint(n)))
    if len(rigid) >= 2:  # the two key objects (the manipulated one and its reference, ordered first)
        out.append(Column(f"{rigid[0]} to {rigid[1]}, xy (cm)", _apart(rigid[0], rigid[1])))
    return out
