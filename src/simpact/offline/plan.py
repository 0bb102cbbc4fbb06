"""Scene-context accessors and absolute-target plans rendered as either action format.

A :class:`Plan` is a list of absolute TCP targets (world frame, metres; yaw in radians about world z with the
fingers pointing down, yaw 0 = the default downward TCP whose fingers open along world y). It renders to the
paper's sampling primitives (PUSH, LIFT, DESCEND, GRASP, RELEASE, ROTATE, MOVE) or to the optimizer's
``move`` / ``gripper_control`` deltas, with every target clamped inside the workspace.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from simpact.core import geometry as geo
from simpact.errors import SimpactError
from simpact.offline import gates

StepKind = Literal["move", "push", "lift", "descend", "grasp", "release", "rotate"]


def yaw_of(q_wxyz: Sequence[float]) -> float:
    """Yaw (rad, about world z) of a body or of the downward TCP: the heading of its x axis."""
    R = geo.quat_to_matrix(np.asarray(q_wxyz, float))
    return float(math.atan2(R[1, 0], R[0, 0]))


def wrap(a: float) -> float:
    return float((a + math.pi) % (2 * math.pi) - math.pi)


@dataclass
class Step:
    kind: StepKind
    p: np.ndarray  # (3,) absolute TCP target after the step, world metres
    yaw: float
    width: float
    why: str = ""


@dataclass
class Plan:
    """Absolute targets from a start TCP; every add clamps into the workspace (minus a margin)."""

    start_p: np.ndarray
    start_yaw: float
    start_width: float
    workspace: Mapping[str, Sequence[float]]
    description: str = ""
    steps: list[Step] = field(default_factory=list)

    @property
    def p(self) -> np.ndarray:
        return self.steps[-1].p if self.steps else self.start_p

    @property
    def yaw(self) -> float:
        return self.steps[-1].yaw if self.steps else self.start_yaw

    @property
    def width(self) -> float:
        return self.steps[-1].width if self.steps else self.start_width

    def _clamp(self, p) -> np.ndarray:
        m = gates.WORKSPACE_MARGIN_M
        out = np.asarray(p, float).copy()
        for i, ax in enumerate("xyz"):
            lo, hi = self.workspace[ax]
            out[i] = float(np.clip(out[i], lo + m, hi - m))
        return out

    def add(
        self, kind: StepKind, p=None, *, yaw: float | None = None, width: float | None = None, why: str = ""
    ) -> Plan:
        self.steps.append(
            Step(
                kind,
                self._clamp(self.p if p is None else p),
                self.yaw if yaw is None else yaw,
                self.width if width is None else float(np.clip(width, 0.0, 0.1)),
                why,
            )
        )
        return self

    # Convenience moves in the vocabulary of the sampling primitives.
    def to(self, xy_or_xyz, why: str = "") -> Plan:
        p = np.asarray(xy_or_xyz, float)
        target = np.array([p[0], p[1], self.p[2] if len(p) == 2 else p[2]])
        return self.add("move", target, why=why)

    def push(self, xy, why: str = "") -> Plan:
        return self.add("push", [xy[0], xy[1], self.p[2]], why=why)

    def z(self, z: float, why: str = "") -> Plan:
        return self.add("lift" if z >= self.p[2] else "descend", [self.p[0], self.p[1], z], why=why)

    def rotate(self, yaw: float, why: str = "") -> Plan:
        return self.add("rotate", yaw=yaw, why=why)

    def grip(self, width: float, why: str = "") -> Plan:
        return self.add("grasp", width=width, why=why)

    def release(self, why: str = "") -> Plan:
        return self.add("release", width=0.1, why=why)

    # Rendering.
    def sampling_actions(self) -> list[dict[str, Any]]:
        out: list[dict[str, Any]] = []
        p, yaw = self.start_p, self.start_yaw
        for s in self.steps:
            d = s.p - p
            r = s.why
            if s.kind in ("move",):
                out.append(
                    {"type": "MOVE", "delta_x": _r(d[0]), "delta_y": _r(d[1]), "delta_z": _r(d[2]), "reasoning": r}
                )
            elif s.kind == "push":
                out.append({"type": "PUSH", "delta_x": _r(d[0]), "delta_y": _r(d[1]), "reasoning": r})
            elif s.kind == "lift":
                out.append({"type": "LIFT", "delta_z": _r(abs(d[2])), "reasoning": r})
            elif s.kind == "descend":
                out.append({"type": "DESCEND", "delta_z": _r(abs(d[2])), "reasoning": r})
            elif s.kind == "rotate":
                out.append({"type": "ROTATE", "delta_yaw": _r(wrap(s.yaw - yaw)), "reasoning": r})
            elif s.kind == "grasp":
                out.append({"type": "GRASP", "width": _r(s.width), "reasoning": r})
            else:
                out.append({"type": "RELEASE", "reasoning": r})
            p, yaw = s.p, s.yaw
        return out

    def optimizer_actions(self) -> list[dict[str, Any]]:
        out: list[dict[str, Any]] = []
        p, yaw = self.start_p, self.start_yaw
        for s in self.steps:
            if s.kind in ("grasp", "release"):
                out.append({"type": "gripper_control", "width": _r(s.width), "reasoning": s.why})
            else:
                d = s.p - p
                out.append(
                    {
                        "type": "move",
                        "delta_x": _r(d[0]),
                        "delta_y": _r(d[1]),
                        "delta_z": _r(d[2]),
                        "delta_roll": 0.0,
                        "delta_pitch": 0.0,
                        "delta_yaw": _r(wrap(s.yaw - yaw)),
                        "reasoning": s.why,
                    }
                )
            p, yaw = s.p, s.yaw
        return out

    def proposal(self, fmt: Literal["sample", "optimize"] = "sample") -> dict[str, Any]:
        acts = self.sampling_actions() if fmt == "sample" else self.optimizer_actions()
        return {"description": self.description, "action_sequence": acts}


def _r(v: float) -> float:
    return round(float(v), 4)


def opening_yaw(direction_xy) -> float:
    """The TCP yaw whose fingers open (and close) along ``direction_xy``, the smaller turn of the two."""
    d = np.asarray(direction_xy, float)
    return (
        wrap(math.atan2(d[1], d[0]) - math.pi / 2)
        if abs(wrap(math.atan2(d[1], d[0]) - math.pi / 2)) <= math.pi / 2
        else wrap(math.atan2(d[1], d[0]) + math.pi / 2)
    )


def unit(v) -> np.ndarray:
    v = np.asarray(v, float)
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-12 else np.zeros_like(v)


class SceneView:
    """Read access to the request's scene context (docs/vlm.md, "The scene context"; built by the planner)."""

    def __init__(self, scene: Mapping[str, Any] | None):
        if not isinstance(scene, Mapping) or "objects" not in scene or "gripper" not in scene:
            raise SimpactError(
                "the offline backend needs request.context['scene'] with 'gripper' and 'objects' "
                "(built by simpact.planning.context.scene_context)"
            )
        self.raw = scene
        g = scene["gripper"]
        self.gripper_p = np.asarray(g["position"], float)
        self.gripper_yaw = yaw_of(g.get("orientation", (0.0, 1.0, 0.0, 0.0)))
        self.gripper_width = float(g.get("width", 0.1))
        ws = scene.get("workspace") or {"x": (0.2, 0.8), "y": (-0.4, 0.4), "z": (0.005, 0.5)}
        self.workspace = {k: tuple(float(v) for v in ws[k]) for k in "xyz"}
        self.objects: Mapping[str, Mapping[str, Any]] = scene["objects"]
        self.roles: Mapping[str, str] = scene.get("object_roles") or {}

    def plan(self, description: str) -> Plan:
        return Plan(self.gripper_p.copy(), self.gripper_yaw, self.gripper_width, self.workspace, description)

    def safe_z(self) -> float:
        """A travel height above every object (5 cm clearance), capped by the workspace."""
        tops = [self.top_z(n) for n in self.objects]
        return float(min(max([0.15, *(t + 0.05 for t in tops)]), self.workspace["z"][1] - 0.01))

    def pos(self, name: str) -> np.ndarray:
        return np.asarray(self.objects[name]["position"], float)

    def size(self, name: str) -> np.ndarray:
        o = self.objects[name]
        if "size" in o:
            return np.asarray(o["size"], float)
        bb = o["bbox"]
        return np.asarray(bb["max"], float) - np.asarray(bb["min"], float)

    def yaw(self, name: str) -> float:
        o = self.objects[name]
        if "yaw" in o:
            return float(o["yaw"])
        return yaw_of(o["orientation"]) if "orientation" in o else 0.0

    def top_z(self, name: str) -> float:
        o = self.objects[name]
        if o.get("kind") == "deformable":
            return float(o["bbox"]["max"][2])
        R = geo.quat_to_matrix(np.asarray(o.get("orientation", (1, 0, 0, 0)), float))
        half = np.abs(R) @ (self.size(name) / 2)
        return float(self.pos(name)[2] + half[2])

    def find(self, words: str, *, role: str | None = None, kind: str | None = None, exclude: Sequence[str] = ()) -> str:
        """The object the instruction means: by perception's role, else by name words; a clear error if none."""
        cands = [
            n
            for n in self.objects
            if n not in exclude and (kind is None or self.objects[n].get("kind", "rigid") == kind)
        ]
        if role is not None:
            by_role = [n for n in cands if self.roles.get(n) == role]
            if len(by_role) == 1:
                return by_role[0]
        toks = [t for t in re.findall(r"[a-z]+", words.lower()) if t not in ("the", "a", "an")]

        def score(n: str) -> int:
            nt = re.findall(r"[a-z]+", n.lower())
            return sum(1 for t in toks if any(t in x or x in t for x in nt if len(x) > 2))

        scored = sorted(cands, key=lambda n: -score(n))
        if scored and score(scored[0]) > 0:
            best = [n for n in scored if score(n) == score(scored[0])]
            if len(best) == 1 or role is None:
                return best[0]
            by_role = [n for n in best if self.roles.get(n) == role]
            return (by_role or best)[0]
        raise SimpactError(
            f"the offline backend cannot tell which object is '{words}' among {sorted(self.objects)}; "
            f"name it in the scene (object_roles) or use a VLM backend (e.g. --vlm gemini:MODEL)"
        )
