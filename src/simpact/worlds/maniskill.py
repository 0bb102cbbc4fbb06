"""ManiSkill 3 (mani-skill 3.0.1, SAPIEN 3, CPU) as a simpact World, through a bridge to its own virtual environment.

Install once: ``simpact worlds install maniskill`` (the venv, and lavapipe for rendering: docs/worlds.md). Then
``simpact demo --world maniskill:PushCube-v1``.

Frames: ManiSkill's world frame (z up, the table top at z = 0, checked by back-projecting the depth); the Panda's
base stands at x = -0.615 facing +x, so "forward" in an instruction is world +x and "left" world +y. The camera is
one of ManiSkill's own: ``render_camera`` (its corner view, the default) or ``base_camera`` (the benchmark's
observation camera, facing the robot), rendered at 512 x 512 by default. Waypoints are simpact TCP poses;
ManiSkill's ``panda_hand_tcp`` has the same axes, so they go to ``pd_ee_pose`` (in the base frame) unrotated. The
gripper width is the distance between the pads, 0 to 0.08 m (wider commands open fully). The verdict is the
task's own ``evaluate()["success"]`` at the end of execution; success at any control step is ``ever_success``.
The goal markers (PushCube's target, PickCube's sphere) are hidden from the camera: the instruction says where to go.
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

TASKS = ("PushCube-v1", "PullCube-v1", "PickCube-v1", "StackCube-v1", "LiftPegUpright-v1")
CAMERAS = ("render_camera", "base_camera")
# Where the Panda can put its TCP over ManiSkill's table (world frame, metres); IK failures beyond it are faults.
# A top-down TCP reaches x = 0.19 at the table (the base is 0.8 m behind): the box's far corners, low down, are
# beyond the arm and give IK faults. z from 1 cm: the fingertips reach about 9.5 mm below the TCP.
WORKSPACE = WorkspaceLimits(x=(-0.45, 0.2), y=(-0.35, 0.35), z=(0.01, 0.5))


def _offset_words(d_world: np.ndarray, base: Pose) -> str:
    """A world-frame displacement as the robot sees it (its base's x forward, y left), in whole centimetres."""
    R = base.as_matrix()[:3, :3]
    fwd, left = (R.T @ np.asarray(d_world, float))[:2] * 100
    parts = [f"{abs(fwd):.0f} cm {'forward' if fwd >= 0 else 'backward'}"] if abs(fwd) >= 0.5 else []
    if abs(left) >= 0.5:
        parts.append(f"{abs(left):.0f} cm to the {'left' if left >= 0 else 'right'}")
    return " and ".join(parts) or "0 cm"


def instruction_for(task: str, objects: list[dict], goal_m, params: dict, base: Pose) -> str:
    """The task's goal in words, from ManiSkill's own success condition (colours as the benchmark paints them)."""
    if task in ("PushCube-v1", "PullCube-v1"):
        d = np.asarray(goal_m, float) - np.asarray(objects[0]["position_m"], float)
        d[2] = 0.0
        verb = "Push" if task == "PushCube-v1" else "Pull"
        extra = "; keep it on the table" if task == "PushCube-v1" else ""
        return (f"{verb} the blue cube {_offset_words(d, base)} of where it is now, to within "
                f"{params['goal_radius'] * 100:.0f} cm{extra}.")
    if task == "PickCube-v1":
        d = np.asarray(goal_m, float) - np.asarray(objects[0]["position_m"], float)
        return (f"Pick up the red cube and hold it still {_offset_words(d, base)} of where it is now, "
                f"with its centre {goal_m[2] * 100:.0f} cm above the table, to within "
                f"{params['goal_thresh'] * 100:.1f} cm.")
    if task == "StackCube-v1":
        return "Stack the red cube on the green cube and let go of it, so that it rests there on its own."
    if task == "LiftPegUpright-v1":
        length = 2 * params["peg_half_length"] * 100
        return (f"Lift the red and blue peg ({length:.0f} cm long, lying on the table) and stand it upright on "
                "one end on the table.")
    raise ConfigError(f"ManiSkill task {task!r} is not wired; tasks: {', '.join(TASKS)}")


class ManiSkillWorld:
    """One ManiSkill task at one seed, behind the bridge. Use as a context manager or call close()."""

    def __init__(self, task: str = "PushCube-v1", seed: int = 0, camera: str = "render_camera", width: int = 512,
                 height: int = 512, show_goal: bool = False, timeout_s: float = 600.0):
        if task not in TASKS:
            raise ConfigError(f"unknown ManiSkill task {task!r}; tasks: {', '.join(TASKS)}")
        if camera not in CAMERAS:
            raise ConfigError(f"unknown ManiSkill camera {camera!r}; cameras: {', '.join(CAMERAS)}")
        self.task = task
        self._view = dict(camera=camera, width=width, height=height, show_goal=show_goal)
        self.client = BridgeClient("maniskill", timeout_s=timeout_s)
        try:
            self.reset(seed)
        except Exception:
            self.client.close()
            raise

    def reset(self, seed: int) -> None:
        """A new episode at ``seed`` in the same server (building ManiSkill's env and its first frame costs 20 s or
        more on a CPU; a reset about 0.2 s)."""
        r = self.client.call("reset", task=self.task, seed=seed, **self._view)
        self.seed = seed
        self.table_top_z_m = r["table_top_z_m"]
        self.goal_m = None if r["goal_m"] is None else np.asarray(r["goal_m"], float)
        self.start_objects = r["objects"]
        self.params = r["task_params"]
        self.dt_s = float(r["dt_s"])
        self.max_steps = r["max_steps"]
        self.robot_base = Pose(position=tuple(r["base"]["position"]), quat_wxyz=tuple(r["base"]["quat_wxyz"]))
        self.instruction = instruction_for(self.task, self.start_objects, self.goal_m, self.params, self.robot_base)
        self.workspace = WORKSPACE

    def observe(self) -> Observation:
        o = self.client.call("observe")
        rgb, depth = o["rgb"], o["depth_m"]
        cam = camera_from_arrays(np.asarray(o["K"]), np.asarray(o["T_world_cam"]), rgb.shape[1], rgb.shape[0],
                                 name=o["camera"])
        grip = GripperState(pose=Pose(position=tuple(o["tcp_m"]), quat_wxyz=tuple(o["tcp_quat_wxyz"])),
                            width_m=min(max(float(o["width_m"]), 0.0), 0.1))
        return Observation(rgb=rgb, depth_m=depth, camera=cam, instruction=self.instruction, gripper=grip,
                           workspace=self.workspace, robot_base=self.robot_base)

    def proprioception(self) -> dict:
        """The server's raw robot state (TCP, pad positions, width) without rendering a frame."""
        o = self.client.call("observe")
        return {k: o[k] for k in ("tcp_m", "tcp_quat_wxyz", "width_m", "fingertips_m", "steps")}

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
                         contacts=r["contacts"], sim_time_s=float(r["steps"]) * self.dt_s)

    def verdict(self) -> Verdict:
        r = self.client.call("verdict")
        return Verdict(bool(r["success"]), self._reason(r), r["metrics"])

    def ground_truth(self) -> list[dict]:
        """The benchmark's own object poses and sizes (for measuring perception; never shown to the planner)."""
        return self.client.call("objects")["objects"]

    def _reason(self, r: dict) -> str:
        m = r["metrics"]
        if "cube_to_goal_m" in m:
            where = f"the cube is {m['cube_to_goal_m'] * 100:.1f} cm from the goal"
        elif "xy_offset_m" in m:
            where = (f"the red cube is {m['xy_offset_m'] * 100:.1f} cm off the green one's axis, "
                     f"{m['z_offset_m'] * 100:.1f} cm above its centre")
        elif "peg_tilt_deg" in m:
            where = f"the peg is tilted {m['peg_tilt_deg']:.0f} deg from upright, its centre {m['peg_z_m'] * 100:.1f} cm up"
        else:
            where = ""
        return (f"ManiSkill {self.task}: {'success' if r['success'] else 'not done'}; {where}, "
                f"{int(m['steps'])} control steps")

    def close(self) -> None:
        self.client.close()

    def __enter__(self) -> ManiSkillWorld:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def make_maniskill(task: str, seed: int = 0, **options) -> ManiSkillWorld:
    return ManiSkillWorld(task, seed, **options)


make_maniskill.tasks = lambda: list(TASKS)  # type: ignore[attr-defined]
