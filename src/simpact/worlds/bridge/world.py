"""``BridgeWorld``: a World whose benchmark runs in its own venv behind a bridge server.

Every benchmark world has the same shape: reset the server at a seed, observe from its reply, refuse waypoints
outside the workspace before any motion, execute, and report the benchmark's own verdict and ground truth. A
benchmark subclasses it with its name, its tasks, and what it reads from the reset reply (the instruction, the
workspace, the robot base) and how it words its verdict.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np

from simpact.core.observation import Observation, camera_from_arrays
from simpact.core.types import GripperState, Pose, Waypoint, WorkspaceLimits
from simpact.errors import ConfigError
from simpact.worlds.bridge.client import BridgeClient
from simpact.worlds.protocol import Execution, Verdict


class BridgeWorld:
    """One task of a bridged benchmark at one seed. Use as a context manager or call close().

    Subclasses set ``benchmark`` (its venv's name), ``tasks``, and implement ``_on_reset(reply)`` (set
    ``instruction``, ``workspace``, ``robot_base``) and ``_reason(reply)`` (the verdict in a sentence)."""

    benchmark: ClassVar[str]
    tasks: ClassVar[tuple[str, ...]]
    instruction: str
    workspace: WorkspaceLimits
    robot_base: Pose | None = None
    dt_s: float = 0.0  # one control step of the server's, in seconds (from the reset reply)

    def __init__(self, task: str, seed: int = 0, *, view: dict[str, Any] | None = None, timeout_s: float = 600.0):
        if task not in self.tasks:
            raise ConfigError(f"unknown {self.benchmark} task {task!r}; tasks: {', '.join(self.tasks)}")
        self.task = task
        self._view = dict(view or {})
        self.client = BridgeClient(self.benchmark, timeout_s=timeout_s)
        try:
            self.reset(seed)
        except Exception:
            self.client.close()
            raise

    def reset(self, seed: int) -> None:
        """A new episode at ``seed`` in the same server process (cheaper than a new world)."""
        r = self.client.call("reset", task=self.task, seed=seed, **self._view)
        self.seed = seed
        self.dt_s = float(r["dt_s"])
        self.start_objects = r["objects"]
        self._on_reset(r)

    def _on_reset(self, reply: dict) -> None:
        raise NotImplementedError

    def _reason(self, reply: dict) -> str:
        raise NotImplementedError

    def observe(self) -> Observation:
        o = self.client.call("observe")
        rgb, depth = o["rgb"], o["depth_m"]
        cam = camera_from_arrays(
            np.asarray(o["K"]), np.asarray(o["T_world_cam"]), rgb.shape[1], rgb.shape[0], name=o["camera"]
        )
        grip = GripperState(
            pose=Pose(position=tuple(o["tcp_m"]), quat_wxyz=tuple(o["tcp_quat_wxyz"])),
            width_m=min(max(float(o["width_m"]), 0.0), 0.1),
        )
        return Observation(
            rgb=rgb,
            depth_m=depth,
            camera=cam,
            instruction=self.instruction,
            gripper=grip,
            workspace=self.workspace,
            robot_base=self.robot_base,
        )

    def execute(self, waypoints: Sequence[Waypoint]) -> Execution:
        t0 = time.perf_counter()
        bad = next((why for w in waypoints if (why := self.workspace.violation(w.pose.position))), None)
        if bad:  # refused before any motion
            return Execution(
                self.observe(),
                time.perf_counter() - t0,
                failure=f"waypoint outside the workspace: {bad}",
                verdict=self.verdict(),
            )
        r = self.client.call(
            "execute",
            waypoints=[
                {
                    "position": list(w.pose.position),
                    "quat_wxyz": list(w.pose.quat_wxyz),
                    "gripper_width_m": w.gripper_width_m,
                    "duration_s": w.duration_s,
                }
                for w in waypoints
            ],
        )
        v = Verdict(bool(r["success"]), self._reason(r), r["metrics"])
        return Execution(
            self.observe(),
            time.perf_counter() - t0,
            failure=r["failure"],
            verdict=v,
            contacts=r["contacts"],
            sim_time_s=float(r["steps"]) * self.dt_s,
        )

    def verdict(self) -> Verdict:
        r = self.client.call("verdict")
        return Verdict(bool(r["success"]), self._reason(r), r["metrics"])

    def ground_truth(self) -> list[dict]:
        """The benchmark's own object poses and sizes (for measuring perception; never shown to the planner)."""
        return self.client.call("objects")["objects"]

    def close(self) -> None:
        self.client.close()

    def __enter__(self) -> BridgeWorld:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
