"""The lab: ground-truth task worlds that a planner sees only through a camera and acts on through waypoints."""

from simpact.lab.registry import make, names, register
from simpact.lab.verdict import Verdict
from simpact.lab.world import Execution, TaskWorld

__all__ = ["Execution", "TaskWorld", "Verdict", "make", "names", "register"]
