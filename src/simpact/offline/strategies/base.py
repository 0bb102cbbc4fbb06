"""What every offline task strategy shares: a judgement, parameters read back from descriptions, final states.

Each strategy's plan is a function of a few named parameters (``params``); proposals state them in their
description as ``(params: k=v, ...)`` so that the optimizer can read back what it tried and move the parameter
the measured error points to. Gate constants live in :mod:`simpact.offline.gates`.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from simpact.core import geometry as geo
from simpact.errors import SimpactError
from simpact.offline import gates
from simpact.offline.plan import Plan, SceneView, unit

_PARAMS_RE = re.compile(r"\(params: ([^)]*)\)")


@dataclass(frozen=True)
class Judgement:
    success: bool
    reasoning: str
    score: float  # closeness to success in [0, 1]; 1.0 only on success
    metrics: Mapping[str, float] = field(default_factory=dict)


def params_text(params: Mapping[str, float]) -> str:
    return "(params: " + ", ".join(f"{k}={v:.4f}" for k, v in params.items()) + ")"


def read_params(description: str) -> dict[str, float]:
    m = _PARAMS_RE.search(description or "")
    if not m:
        return {}
    out = {}
    for kv in m.group(1).split(","):
        k, _, v = kv.strip().partition("=")
        try:
            out[k] = float(v)
        except ValueError:
            continue
    return out


def final_objects(entry: Mapping[str, Any]) -> Mapping[str, Any]:
    snaps = entry["context"].get("snapshots") or []
    return (snaps[-1] if snaps else entry.get("initial") or {}).get("objects", {})


def size_in(view: SceneView, objs: Mapping[str, Any], name: str) -> np.ndarray:
    """An object's size in a snapshot: the snapshot's own ``size`` where it has one (a real outcome is perceived
    anew, with a new object frame), else the scene context's."""
    o = objs.get(name) or {}
    return np.asarray(o["size"], float) if "size" in o else view.size(name)


def final_gripper(entry: Mapping[str, Any]) -> Mapping[str, Any]:
    snaps = entry["context"].get("snapshots") or []
    return (snaps[-1] if snaps else entry.get("initial") or {}).get("gripper", {})


def tilt_deg(q_wxyz) -> float:
    return float(np.degrees(geo.tilt_angle(np.asarray(q_wxyz, float))))


def closeness(err: float, scale: float) -> float:
    """1 at zero error, 0.5 at ``scale``, falling towards 0."""
    return float(1.0 / (1.0 + (abs(err) / scale) ** 2))


class OfflineTask:
    name: str
    pattern: re.Pattern
    defaults: dict[str, float]
    ranges: dict[str, tuple[float, float]]  # sampling ranges of each parameter

    def matches(self, instruction: str) -> bool:
        """Whether this strategy plans ``instruction`` (a lab strategy: its pattern)."""
        return bool(self.pattern.search(instruction or ""))

    def build(self, view: SceneView, instruction: str, params: Mapping[str, float]) -> Plan:
        raise NotImplementedError

    def judge(self, view: SceneView, instruction: str, entry: Mapping[str, Any]) -> Judgement:
        raise NotImplementedError

    def correct(self, view: SceneView, instruction: str, params: dict[str, float], j: Judgement) -> dict[str, float]:
        """New parameters from the best rollout's parameters and its measured error."""
        raise NotImplementedError

    def verify(self, view: SceneView, instruction: str, params: Mapping[str, float]) -> Judgement:
        """A judgement without simulation: are the parameters inside the range known to work?"""
        return Judgement(True, f"{self.name}: parameters look plausible {params_text(params)}", 0.5)

    # Shared.
    def sample(self, view: SceneView, instruction: str, rng: np.random.Generator, n: int) -> list[Plan]:
        plans = []
        for _ in range(n):
            p = {k: float(rng.uniform(*self.ranges[k])) if k in self.ranges else v for k, v in self.defaults.items()}
            plans.append(self._plan(view, instruction, p))
        return plans

    def _plan(self, view: SceneView, instruction: str, p: Mapping[str, float]) -> Plan:
        plan = self.build(view, instruction, p)
        plan.description = f"{plan.description} {params_text(p)}"
        return plan

    def clip(self, p: dict[str, float]) -> dict[str, float]:
        wide = {k: (lo - 0.5 * (hi - lo), hi + 0.5 * (hi - lo)) for k, (lo, hi) in self.ranges.items()}
        return {k: float(np.clip(v, *wide[k])) if k in wide else v for k, v in p.items()}


def released(entry, min_width=gates.RELEASED_WIDTH_M) -> bool:
    return float(final_gripper(entry).get("width", 0.0)) >= min_width


def clear_of(entry, position, size, clearance=gates.RELEASED_CLEARANCE_M) -> bool:
    """The final TCP is at least ``clearance`` away from an object's box (centre ``position``, full ``size``):
    above its top, or beside it. An open hand still around the object has not let it go."""
    tcp = np.asarray(final_gripper(entry).get("position", (np.inf, np.inf, np.inf)), float)
    c, half = np.asarray(position, float), np.asarray(size, float) / 2
    above = tcp[2] - (c[2] + half[2])
    beside = float(np.linalg.norm(tcp[:2] - c[:2])) - float(np.max(half[:2]))
    return bool(above >= clearance or beside >= clearance)


def perp(u) -> np.ndarray:
    return np.array([-u[1], u[0]])


def sign(x: float) -> float:
    return 1.0 if x >= 0 else -1.0


def half_extent_along(size, yaw: float, direction) -> float:
    """Half the footprint's extent of a box (``size``, ``yaw``) along the table direction ``direction``."""
    d = unit(np.asarray(direction, float)[:2])
    ax, ay = np.array([math.cos(yaw), math.sin(yaw)]), np.array([-math.sin(yaw), math.cos(yaw)])
    return float(size[0] / 2 * abs(d @ ax) + size[1] / 2 * abs(d @ ay))


def the_deformable(view, words: str, what: str) -> str:
    """The scene's only deformable object, or the one whose name matches ``words`` when there are several."""
    names = [n for n, o in view.objects.items() if o.get("kind") == "deformable"]
    if not names:
        raise SimpactError(f"the offline backend found no deformable {what} in the scene context")
    return view.find(words, role="target", kind="deformable") if len(names) > 1 else names[0]
