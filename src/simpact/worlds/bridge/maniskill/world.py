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

import numpy as np

from simpact.core.types import Pose, WorkspaceLimits
from simpact.errors import ConfigError
from simpact.worlds.bridge.world import BridgeWorld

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
        return (
            f"{verb} the blue cube {_offset_words(d, base)} of where it is now, to within "
            f"{params['goal_radius'] * 100:.0f} cm{extra}."
        )
    if task == "PickCube-v1":
        d = np.asarray(goal_m, float) - np.asarray(objects[0]["position_m"], float)
        return (
            f"Pick up the red cube and hold it still {_offset_words(d, base)} of where it is now, "
            f"with its centre {goal_m[2] * 100:.0f} cm above the table, to within "
            f"{params['goal_thresh'] * 100:.1f} cm."
        )
    if task == "StackCube-v1":
        return "Stack the red cube on the green cube and let go of it, so that it rests there on its own."
    if task == "LiftPegUpright-v1":
        length = 2 * params["peg_half_length"] * 100
        return (
            f"Lift the red and blue peg ({length:.0f} cm long, lying on the table) and stand it upright on "
            "one end on the table."
        )
    raise ConfigError(f"ManiSkill task {task!r} is not wired; tasks: {', '.join(TASKS)}")


class ManiSkillWorld(BridgeWorld):
    """One ManiSkill task at one seed, behind the bridge. Use as a context manager or call close()."""

    benchmark = "maniskill"
    tasks = TASKS

    def __init__(
        self,
        task: str = "PushCube-v1",
        seed: int = 0,
        camera: str = "render_camera",
        width: int = 512,
        height: int = 512,
        show_goal: bool = False,
        timeout_s: float = 600.0,
    ):
        if camera not in CAMERAS:
            raise ConfigError(f"unknown ManiSkill camera {camera!r}; cameras: {', '.join(CAMERAS)}")
        # Building ManiSkill's env and its first frame costs 20 s or more on a CPU; a reset about 0.2 s.
        super().__init__(
            task, seed, view=dict(camera=camera, width=width, height=height, show_goal=show_goal), timeout_s=timeout_s
        )

    def _on_reset(self, r: dict) -> None:
        self.table_top_z_m = r["table_top_z_m"]
        self.goal_m = None if r["goal_m"] is None else np.asarray(r["goal_m"], float)
        self.params = r["task_params"]
        self.max_steps = r["max_steps"]
        self.robot_base = Pose(position=tuple(r["base"]["position"]), quat_wxyz=tuple(r["base"]["quat_wxyz"]))
        self.instruction = instruction_for(self.task, self.start_objects, self.goal_m, self.params, self.robot_base)
        self.workspace = WORKSPACE

    def proprioception(self) -> dict:
        """The server's raw robot state (TCP, pad positions, width), from an ``observe`` (which renders a frame)."""
        o = self.client.call("observe")
        return {k: o[k] for k in ("tcp_m", "tcp_quat_wxyz", "width_m", "fingertips_m", "steps")}

    def _reason(self, r: dict) -> str:
        m = r["metrics"]
        if "cube_to_goal_m" in m:
            where = f"the cube is {m['cube_to_goal_m'] * 100:.1f} cm from the goal"
        elif "xy_offset_m" in m:
            where = (
                f"the red cube is {m['xy_offset_m'] * 100:.1f} cm off the green one's axis, "
                f"{m['z_offset_m'] * 100:.1f} cm above its centre"
            )
        elif "peg_tilt_deg" in m:
            where = (
                f"the peg is tilted {m['peg_tilt_deg']:.0f} deg from upright, its centre {m['peg_z_m'] * 100:.1f} cm up"
            )
        else:
            where = ""
        return (
            f"ManiSkill {self.task}: {'success' if r['success'] else 'not done'}; {where}, "
            f"{int(m['steps'])} control steps"
        )


def make_maniskill(task: str, seed: int = 0, **options) -> ManiSkillWorld:
    return ManiSkillWorld(task, seed, **options)


make_maniskill.tasks = lambda: list(TASKS)  # type: ignore[attr-defined]
