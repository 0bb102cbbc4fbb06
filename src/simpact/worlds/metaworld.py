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

import time
from collections.abc import Sequence

import numpy as np

from simpact.core.observation import Observation, camera_from_arrays
from simpact.core.types import GripperState, Pose, Waypoint, WorkspaceLimits
from simpact.errors import ConfigError
from simpact.worlds.bridge.client import BridgeClient
from simpact.worlds.protocol import Execution, Verdict

TASKS = ("push", "push-wall", "sweep-into", "pick-place")
# The robot base in Meta-World's world frame: at the origin, facing +y.
BASE_POSE = Pose(position=(0.0, 0.0, 0.0), quat_wxyz=(float(np.sqrt(0.5)), 0.0, 0.0, float(np.sqrt(0.5))))


def _offset_words(d_world: np.ndarray) -> str:
    """A world-frame displacement as the robot sees it: forward = +y, left = -x."""
    fwd, left = float(d_world[1]) * 100, float(-d_world[0]) * 100
    parts = [f"{abs(fwd):.0f} cm {'forward' if fwd >= 0 else 'backward'}",
             f"{abs(left):.0f} cm to the {'left' if left >= 0 else 'right'}"]
    return " and ".join(parts)


def instruction_for(task: str, obj_m: np.ndarray, goal_m: np.ndarray) -> str:
    d = np.asarray(goal_m) - np.asarray(obj_m)
    if task == "push":
        return f"Push the red puck {_offset_words(d)} of where it is now, to within 5 cm."
    if task == "push-wall":
        return (f"Push the red puck {_offset_words(d)} of where it is now, to within 5 cm. A wall stands on the "
                "table; the puck must not be lifted.")
    if task == "sweep-into":
        return "Sweep the grey block across the table into the square hole in the table."
    if task == "pick-place":
        return (f"Pick up the red puck and hold it {_offset_words(d)} of where it is now and "
                f"{goal_m[2] * 100:.0f} cm above the table, to within 7 cm.")
    raise ConfigError(f"Meta-World task {task!r} is not wired; tasks: {', '.join(TASKS)}")


class MetaWorldWorld:
    """One Meta-World task at one seed, behind the bridge. Use as a context manager or call close()."""

    def __init__(self, task: str = "push", seed: int = 0, camera: str = "corner4", width: int = 640,
                 height: int = 480, timeout_s: float = 600.0):
        if task not in TASKS:
            raise ConfigError(f"unknown Meta-World task {task!r}; tasks: {', '.join(TASKS)}")
        self.task = task
        self._view = {"camera": camera, "width": width, "height": height}
        self.client = BridgeClient("metaworld", timeout_s=timeout_s)
        try:
            self.reset(seed)
        except Exception:
            self.client.close()
            raise

    def reset(self, seed: int) -> None:
        """A new episode at ``seed`` in the same bridge process (cheaper than a new world)."""
        r = self.client.call("reset", task=self.task, seed=seed, **self._view)
        self.seed = seed
        self.goal_m = np.asarray(r["goal_m"], float)
        self.start_objects = r["objects"]
        obj = np.asarray(self.start_objects[0]["position_m"], float)
        self.instruction = instruction_for(self.task, obj, self.goal_m)
        off = np.asarray(r["tcp_to_mocap_m"], float)
        lo, hi = np.asarray(r["workspace"]["low"]) - off, np.asarray(r["workspace"]["high"]) - off
        self.workspace = WorkspaceLimits(x=(float(lo[0]), float(hi[0])), y=(float(lo[1]), float(hi[1])),
                                         z=(max(float(lo[2]), 0.0), float(hi[2])))

    def observe(self) -> Observation:
        o = self.client.call("observe")
        rgb, depth = o["rgb"], o["depth_m"]
        cam = camera_from_arrays(np.asarray(o["K"]), np.asarray(o["T_world_cam"]), rgb.shape[1], rgb.shape[0],
                                 name=o["camera"])
        grip = GripperState(pose=Pose(position=tuple(o["tcp_m"]), quat_wxyz=tuple(o["tcp_quat_wxyz"])),
                            width_m=min(float(o["width_m"]), 0.1))
        return Observation(rgb=rgb, depth_m=depth, camera=cam, instruction=self.instruction, gripper=grip,
                           workspace=self.workspace, robot_base=BASE_POSE)

    def execute(self, waypoints: Sequence[Waypoint]) -> Execution:
        t0 = time.perf_counter()
        bad = next((v for w in waypoints if (v := self.workspace.violation(w.pose.position))), None)
        if bad:  # refused before any motion
            return Execution(self.observe(), time.perf_counter() - t0, failure=f"waypoint outside the workspace: {bad}",
                             verdict=self.verdict())
        r = self.client.call("execute", waypoints=[
            {"position": list(w.pose.position), "quat_wxyz": list(w.pose.quat_wxyz),
             "gripper_width_m": w.gripper_width_m, "duration_s": w.duration_s} for w in waypoints])
        v = Verdict(bool(r["success"]), self._reason(r), r["metrics"])
        return Execution(self.observe(), time.perf_counter() - t0, failure=r["failure"], verdict=v,
                         contacts=r["contacts"], sim_time_s=float(r["steps"]) * 0.0125)

    def verdict(self) -> Verdict:
        r = self.client.call("verdict")
        return Verdict(bool(r["success"]), self._reason(r), r["metrics"])

    def ground_truth(self) -> list[dict]:
        """The benchmark's own object poses and sizes (for measuring perception; never shown to the planner)."""
        return self.client.call("objects")["objects"]

    def _reason(self, r: dict) -> str:
        m = r["metrics"]
        dist = m.get("obj_to_target")
        where = f"the object is {dist * 100:.1f} cm from the goal" if dist is not None else ""
        return f"Meta-World {self.task}: {'success' if r['success'] else 'not done'}; {where}, {int(m['steps'])} steps"

    def close(self) -> None:
        self.client.close()

    def __enter__(self) -> MetaWorldWorld:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def make_metaworld(task: str, seed: int = 0, **options) -> MetaWorldWorld:
    return MetaWorldWorld(task, seed, **options)


make_metaworld.tasks = lambda: list(TASKS)  # type: ignore[attr-defined]
