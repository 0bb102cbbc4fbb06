"""A run directory read back for the report: its proposals, rollouts, VLM calls and attempts as frozen values.

Everything is read from the files the planner and the replanning loop write (docs/planning.md, "Run directory");
nothing is re-simulated and no pickle is loaded. A rollout's states are in the planning (table) frame: the start
is the scene's pose of each object (``scene/scene.json``), then one state after each action (``rollout.json``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from simpact.core.io import read_json
from simpact.errors import ConfigError


@dataclass(frozen=True)
class ObjectState:
    """One object at one moment: its position (table frame, metres), tilt from upright (degrees, rigid objects
    only) and, for a rope, its centreline and, for other deformables, its keypoints."""

    position_m: tuple[float, float, float]
    tilt_deg: float | None = None
    centerline_m: tuple[tuple[float, ...], ...] = ()
    keypoints_m: tuple[tuple[float, ...], ...] = ()


@dataclass(frozen=True)
class RolloutView:
    rel: str  # e.g. rollouts/0003, relative to its planning run
    ok: bool
    failure: str | None
    states: tuple[Mapping[str, ObjectState], ...]  # the start, then after each action
    screenshots: tuple[Path, ...]  # the initial screenshot (when written), then one after each action
    has_initial_shot: bool
    animation: Path | None


@dataclass(frozen=True)
class StepView:
    """One proposal of the history (``result.json``)."""

    index: int
    stage: str
    iteration: int
    proposal: Mapping[str, Any] | None
    waypoints: tuple[Mapping[str, Any], ...]
    rollout: RolloutView | None
    verdict: Mapping[str, Any] | None
    error: str | None

    @property
    def actions(self) -> list[Mapping[str, Any]]:
        return list((self.proposal or {}).get("action_sequence") or [])


@dataclass(frozen=True)
class CallView:
    """One journaled VLM call (``calls/NNNN_role/``)."""

    name: str
    role: str
    request: Mapping[str, Any]
    reply: Mapping[str, Any] | None
    error: Mapping[str, Any] | None
    images: tuple[Path, ...]


@dataclass(frozen=True)
class PlanView:
    """One planning run: the run directory itself, or a demo's ``attempt_N``."""

    root: Path
    title: str
    result: Mapping[str, Any] | None
    steps: tuple[StepView, ...]
    calls: tuple[CallView, ...]
    instruction: str
    roles: Mapping[str, str]
    start: Mapping[str, ObjectState]

    @property
    def chosen_index(self) -> int | None:
        c = (self.result or {}).get("chosen_index")
        return int(c) if c is not None else None

    @property
    def k_max(self) -> int | None:
        k = ((self.result or {}).get("config") or {}).get("k_max")
        return int(k) if k is not None else None

    def object_names(self) -> list[str]:
        """Objects in the order a reader wants them: the manipulated (target) ones first, then the rest."""
        names = list(self.start)
        for st in self.steps:
            for s in st.rollout.states if st.rollout else ():
                names += [n for n in s if n not in names]
        rank = {"target": 0, "manipulated": 0, "tool": 1, "reference": 2, "obstacle": 3}
        return sorted(dict.fromkeys(names), key=lambda n: (rank.get(self.roles.get(n, ""), 4), names.index(n)))


@dataclass(frozen=True)
class AttemptView:
    number: int
    plan: PlanView
    record: Mapping[str, Any] | None  # attempt.json: the judge and the world on the real outcome
    after_rgb: Path | None
    after: Mapping[str, ObjectState] | None  # the perceived real outcome (table frame)

    @property
    def executed(self) -> bool:
        return self.after_rgb is not None


@dataclass(frozen=True)
class RunView:
    root: Path
    demo: Mapping[str, Any] | None
    plans: tuple[PlanView, ...]
    attempts: tuple[AttemptView, ...] = ()
    invocations: tuple[Mapping[str, Any], ...] = field(default_factory=tuple)


def is_run_dir(root: Path) -> bool:
    """A planning run has ``run.json``; a demo has ``demo.json`` or ``attempt_N/run.json``."""
    return (root / "run.json").is_file() or (root / "demo.json").is_file() or any(root.glob("attempt_*/run.json"))


def load_run(root: str | Path) -> RunView:
    """The run directory ``root`` read back; anything else is refused with what to do instead."""
    root = Path(root)
    if not root.is_dir():
        raise ConfigError(f"{root} is not a directory; give a run directory (simpact plan OBS --out RUN_DIR)")
    if not is_run_dir(root):
        what = ""
        if (root / "instruction.txt").is_file() and (root / "rgb.png").is_file():
            what = f" It looks like an observation directory: plan it first, `simpact plan {root} --out RUN_DIR`."
        raise ConfigError(
            f"{root} is not a run directory: it has no run.json (written by `simpact plan OBS --out RUN_DIR` and "
            f"`simpact demo TASK --out RUN_DIR`).{what}"
        )
    from simpact.planning.report.totals import read_invocations

    dirs = sorted((p for p in root.glob("attempt_*") if p.is_dir()), key=lambda p: int(p.name.split("_")[1]))
    attempts = tuple(_attempt(d) for d in dirs)
    plans = tuple(a.plan for a in attempts) if attempts else (_plan(root, "plan"),)
    return RunView(root, read_json(root / "demo.json"), plans, attempts, tuple(read_invocations(root)))


def _attempt(d: Path) -> AttemptView:
    after_scene = d / "after" / "scene" / "scene.json"
    rgb = d / "after" / "rgb.png"
    return AttemptView(
        int(d.name.split("_")[1]),
        _plan(d, f"attempt {d.name.split('_')[1]}"),
        read_json(d / "attempt.json"),
        rgb if rgb.is_file() else None,
        _scene_states(read_json(after_scene)) if after_scene.is_file() else None,
    )


def _plan(root: Path, title: str) -> PlanView:
    result = read_json(root / "result.json")
    start = _scene_states(read_json(root / "scene" / "scene.json"))
    steps = tuple(_step(root, s, start) for s in (result or {}).get("history", []))
    instruction = ""
    if (root / "observation" / "instruction.txt").is_file():
        instruction = (root / "observation" / "instruction.txt").read_text(encoding="utf-8").strip()
    labels = read_json(root / "scene" / "labels.json") or {}
    return PlanView(root, title, result, steps, _calls(root), instruction, dict(labels.get("roles") or {}), start)


def _step(root: Path, s: Mapping[str, Any], start: Mapping[str, ObjectState]) -> StepView:
    rel = s.get("rollout_dir")
    return StepView(
        int(s.get("index", 0)),
        str(s.get("stage", "")),
        int(s.get("iteration", 0) or 0),
        s.get("proposal"),
        tuple(s.get("waypoints") or ()),
        _rollout(root, rel, start) if rel else None,
        s.get("verdict"),
        s.get("error"),
    )


def _rollout(root: Path, rel: str, start: Mapping[str, ObjectState]) -> RolloutView | None:
    d = root / rel
    ctx = read_json(d / "rollout.json")
    if ctx is None:
        return None
    states = [dict(start)] + [
        {n: _state(o) for n, o in (snap.get("objects") or {}).items()} for snap in ctx.get("snapshots") or []
    ]
    initial = d / "rollout_screenshot_initial.png"
    shots = [d / str(snap["screenshot"]) for snap in ctx.get("snapshots") or [] if snap.get("screenshot")]
    anim = d / str(ctx["animation"]) if ctx.get("animation") else None
    return RolloutView(
        rel,
        bool(ctx.get("ok", True)),
        ctx.get("failure"),
        tuple(states),
        tuple(([initial] if initial.is_file() else []) + [p for p in shots if p.is_file()]),
        initial.is_file(),
        anim if anim is not None and anim.is_file() else None,
    )


def _calls(root: Path) -> tuple[CallView, ...]:
    d = root / "calls"
    out = []
    for c in sorted(d.glob("[0-9]*_*")) if d.is_dir() else []:
        req = read_json(c / "request.json") or {}
        images = tuple(c / str(n) for n in req.get("images") or [])
        out.append(
            CallView(
                c.name,
                str(req.get("role") or c.name.split("_", 1)[1]),
                req,
                read_json(c / "reply.json"),
                read_json(c / "error.json"),
                images,
            )
        )
    return tuple(out)


def tilt_deg(quat_wxyz) -> float:
    """The angle between the object's z axis and the world's z axis, in degrees."""
    w, x, y, z = (float(v) for v in quat_wxyz)
    n = w * w + x * x + y * y + z * z
    zz = 1.0 - 2.0 * (x * x + y * y) / n if n > 0 else 1.0
    return float(np.degrees(np.arccos(np.clip(zz, -1.0, 1.0))))


def _state(o: Mapping[str, Any]) -> ObjectState:
    pos = tuple(float(v) for v in (o.get("position") or (0.0, 0.0, 0.0)))
    q = o.get("orientation")
    return ObjectState(
        (pos[0], pos[1], pos[2]),
        tilt_deg(q) if q is not None else None,
        tuple(tuple(float(v) for v in p) for p in o.get("centerline") or ()),
        tuple(tuple(float(v) for v in p) for p in o.get("keypoints") or ()),
    )


def _scene_states(scene: Mapping[str, Any] | None) -> dict[str, ObjectState]:
    """Each object's pose as the scene gives it (rigid: its pose; deformable: the mean of its points)."""
    out: dict[str, ObjectState] = {}
    for o in (scene or {}).get("objects") or []:
        pose = o.get("pose") or {}
        p = pose.get("position") or (0.0, 0.0, 0.0)
        q = pose.get("quat_wxyz")
        out[str(o["name"])] = ObjectState(
            (float(p[0]), float(p[1]), float(p[2])), tilt_deg(q) if q is not None else None
        )
    for d in (scene or {}).get("deformables") or []:
        pts = np.asarray(d.get("particles_m") or [], float).reshape(-1, 3)
        if len(pts):
            c = pts.mean(axis=0)
            line = tuple(tuple(float(v) for v in p) for p in pts) if d.get("solver") == "pd" else ()
            out[str(d["name"])] = ObjectState((float(c[0]), float(c[1]), float(c[2])), centerline_m=line)
    return out
