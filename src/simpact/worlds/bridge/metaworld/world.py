"""Meta-World (v3 tasks, MuJoCo 3.3) as a simpact World, through a bridge to its own virtual environment.

Install once: ``simpact worlds install metaworld``. Then ``simpact demo --world metaworld:push-wall``.

Frames: Meta-World's world frame is the Sawyer's base (origin at the base, z up, the table top at z = 0 for
push, push-wall and pick-place, 0.05 m for sweep-into's raised top); the robot faces +y, so the observation's
``robot_base`` is yawed +90 degrees and "forward" in an instruction means world +y, "left" world -x. The camera
is one of Meta-World's own (``corner4`` by default), turned right way up by the bridge. The verdict is
Meta-World's own ``evaluate_state`` success at the end of execution (the benchmark's episodes count success at
any step; that is reported as ``ever_success``). The goal markers are hidden from the camera: the instruction
says where to go, in centimetres relative to the object, from the robot's point of view.
"""

from __future__ import annotations

import numpy as np

from simpact.core.types import Pose, WorkspaceLimits
from simpact.errors import ConfigError
from simpact.worlds.bridge.world import BridgeWorld

TASKS = ("push", "push-wall", "sweep-into", "pick-place")
# The robot base in Meta-World's world frame: at the origin, facing +y.
BASE_POSE = Pose(position=(0.0, 0.0, 0.0), quat_wxyz=(float(np.sqrt(0.5)), 0.0, 0.0, float(np.sqrt(0.5))))


def _offset_words(d_world: np.ndarray) -> str:
    """A world-frame displacement as the robot sees it: forward = +y, left = -x."""
    fwd, left = float(d_world[1]) * 100, float(-d_world[0]) * 100
    parts = [
        f"{abs(fwd):.0f} cm {'forward' if fwd >= 0 else 'backward'}",
        f"{abs(left):.0f} cm to the {'left' if left >= 0 else 'right'}",
    ]
    return " and ".join(parts)


def instruction_for(task: str, obj_m: np.ndarray, goal_m: np.ndarray) -> str:
    d = np.asarray(goal_m) - np.asarray(obj_m)
    if task == "push":
        return f"Push the red puck {_offset_words(d)} of where it is now, to within 5 cm."
    if task == "push-wall":
        return (
            f"Push the red puck {_offset_words(d)} of where it is now, to within 5 cm. A wall stands on the "
            "table; the puck must not be lifted."
        )
    if task == "sweep-into":
        return "Sweep the grey block across the table into the square hole in the table."
    if task == "pick-place":
        return (
            f"Pick up the red puck and hold it {_offset_words(d)} of where it is now and "
            f"{goal_m[2] * 100:.0f} cm above the table, to within 7 cm."
        )
    raise ConfigError(f"Meta-World task {task!r} is not wired; tasks: {', '.join(TASKS)}")


class MetaWorldWorld(BridgeWorld):
    """One Meta-World task at one seed, behind the bridge. Use as a context manager or call close()."""

    benchmark = "metaworld"
    tasks = TASKS
    robot_base = BASE_POSE

    def __init__(
        self,
        task: str = "push",
        seed: int = 0,
        camera: str = "corner4",
        width: int = 640,
        height: int = 480,
        timeout_s: float = 600.0,
    ):
        super().__init__(task, seed, view={"camera": camera, "width": width, "height": height}, timeout_s=timeout_s)

    def _on_reset(self, r: dict) -> None:
        self.goal_m = np.asarray(r["goal_m"], float)
        obj = np.asarray(self.start_objects[0]["position_m"], float)
        self.instruction = instruction_for(self.task, obj, self.goal_m)
        off = np.asarray(r["tcp_to_mocap_m"], float)
        lo, hi = np.asarray(r["workspace"]["low"]) - off, np.asarray(r["workspace"]["high"]) - off
        self.workspace = WorkspaceLimits(
            x=(float(lo[0]), float(hi[0])), y=(float(lo[1]), float(hi[1])), z=(max(float(lo[2]), 0.0), float(hi[2]))
        )

    def _reason(self, r: dict) -> str:
        m = r["metrics"]
        dist = m.get("obj_to_target")
        where = f"the object is {dist * 100:.1f} cm from the goal" if dist is not None else ""
        return f"Meta-World {self.task}: {'success' if r['success'] else 'not done'}; {where}, {int(m['steps'])} steps"


def make_metaworld(task: str, seed: int = 0, **options) -> MetaWorldWorld:
    return MetaWorldWorld(task, seed, **options)


make_metaworld.tasks = lambda: list(TASKS)  # type: ignore[attr-defined]
