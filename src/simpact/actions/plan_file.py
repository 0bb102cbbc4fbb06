"""Plan files: either action format (sampling primitives or the optimizer's move/gripper_control, as a
``{"action_proposals": [...]}`` object, one proposal, or a bare list), or explicit waypoints
(``{"waypoints": [{"position", "orientation", "gripper_width", "duration"}, ...]}``, the rollout-context form)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from simpact.actions.action2pose import MotionLimits, action_to_waypoints
from simpact.actions.parse import parse_proposals
from simpact.actions.primitives import Action
from simpact.core.types import GripperState, Waypoint, WorkspaceLimits
from simpact.errors import ActionParseError, ConfigError


def load_plan(source: str | Path | dict | list, proposal: int = 0) -> tuple[Action, ...] | list[Waypoint]:
    """Actions of proposal ``proposal``, or a list of waypoints if the plan gives them explicitly."""
    data: Any = source
    if isinstance(source, (str, Path)):
        p = Path(source)
        if not p.exists():
            raise ConfigError(f"plan file {p} does not exist")
        try:
            data = json.loads(p.read_text())
        except json.JSONDecodeError as exc:
            raise ActionParseError(f"plan file {p} is not valid JSON: {exc}", raw=p.read_text()) from exc
    if isinstance(data, dict) and "waypoints" in data:
        try:
            return [Waypoint.from_context(w) for w in data["waypoints"]]
        except (KeyError, TypeError, ValueError) as exc:
            raise ActionParseError(f"invalid waypoint list: {exc}", raw=data["waypoints"]) from exc
    props = parse_proposals(data).action_proposals
    if not 0 <= proposal < len(props):
        raise ConfigError(f"the plan has {len(props)} proposals; --proposal must be in 0..{len(props) - 1}")
    return props[proposal].action_sequence


def plan_waypoints(
    plan, start: GripperState, workspace: WorkspaceLimits | None = None, limits: MotionLimits = MotionLimits()
) -> list[Waypoint]:
    if plan and isinstance(plan[0], Waypoint):
        if workspace is not None:
            from simpact.errors import WorkspaceViolation

            for i, w in enumerate(plan):
                why = workspace.violation(w.pose.position)
                if why:
                    raise WorkspaceViolation(f"waypoint {i}: {why}", raw=w.to_context(), index=i)
        return list(plan)
    return action_to_waypoints(plan, start, workspace=workspace, limits=limits)
