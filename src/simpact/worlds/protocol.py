"""The world boundary: what simpact needs from anything it plans for (a lab world, a benchmark, a real robot).

A world gives observations and executes end-effector waypoints; an evaluation world can also say whether the
task is done. Its instruction, three methods and one optional one, returning frozen values (docs/worlds.md says
what a world must guarantee about frames, gripper widths, timing and faults):

    instruction: str                               # the task in words
    observe() -> Observation                       # one calibrated RGB-D frame, the instruction, proprioception
    execute(waypoints) -> Execution                # track them; report a fault instead of raising mid-motion
    close() -> None                                # release the simulator, the bridge server or the robot
    verdict() -> Verdict                           # optional: ground-truth success (benchmarks and the lab)
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

from simpact.core.observation import Observation
from simpact.core.types import Waypoint


@dataclass(frozen=True)
class Verdict:
    """A world's own judgement of its state: success, the measured quantities behind it, a one-line reason."""

    success: bool
    reason: str
    metrics: Mapping[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict:
        return {
            "success": self.success,
            "reason": self.reason,
            "metrics": {k: _num(v) for k, v in self.metrics.items()},
        }


@dataclass(frozen=True, eq=False)
class Execution:
    """What executing waypoints gave: the observation afterwards, the wall time, and a fault if there was one.

    ``failure`` is None on success; otherwise the world stopped moving at the fault and says why (a robot error,
    an unreachable waypoint, a simulation that diverged). ``verdict`` is the world's ground truth when it has
    one (never shown to the planner); ``contacts`` maps "a|b" body pairs to whether they touched, in the
    world's own body names, where the world can tell.
    """

    observation: Observation | None
    seconds: float = 0.0
    failure: str | None = None
    verdict: Verdict | None = None
    contacts: Mapping[str, bool] = field(default_factory=dict)
    sim_time_s: float = 0.0

    @property
    def ok(self) -> bool:
        return self.failure is None

    def to_json(self) -> dict:
        v = self.verdict.to_json() if self.verdict is not None else {"success": None, "reason": "", "metrics": {}}
        return {
            **v,
            "seconds": round(self.seconds, 3),
            "sim_time_s": round(self.sim_time_s, 3),
            "contacts": dict(self.contacts),
            "failure": self.failure,
        }


@runtime_checkable
class World(Protocol):
    """Anything simpact can plan for. Frames: observations and waypoints in one right-handed, z-up world frame."""

    @property
    def instruction(self) -> str:
        """The task in words, as a user would give it (a plain attribute satisfies this)."""
        ...

    def observe(self) -> Observation: ...

    def execute(self, waypoints: Sequence[Waypoint]) -> Execution: ...

    def close(self) -> None: ...


def world_verdict(world: Any) -> Verdict | None:
    """The world's ground-truth verdict if it offers one (the optional ``verdict()`` method), else None."""
    fn = getattr(world, "verdict", None)
    return fn() if callable(fn) else None


def _num(v):
    if isinstance(v, bool):
        return v
    try:
        return round(float(v), 5)
    except (TypeError, ValueError):
        return v
