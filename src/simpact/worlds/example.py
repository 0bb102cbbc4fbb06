"""A minimal world, as a template for your own: one red box on a table, a camera, and "push it forward".

It implements the whole :class:`~simpact.worlds.protocol.World` contract in under a hundred lines, using simpact's
own MuJoCo simulator as its "reality": ``observe()`` renders RGB-D from its camera with the robot's
proprioception and workspace, ``execute()`` tracks the waypoints and reports a fault instead of raising,
``verdict()`` says whether the box moved forward by at least 5 cm without toppling. Its world frame can sit
anywhere: ``table_height_m`` puts the table top at that height (a robot whose base is its world frame).
Registered as ``example`` (``--world example:push``).
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from simpact.core import geometry as geo
from simpact.core.observation import Observation
from simpact.core.scene import GripperSpec, RigidObject, SceneSpec
from simpact.core.types import (
    CameraIntrinsics,
    CameraSpec,
    GripperState,
    Pose,
    Waypoint,
    WorkspaceLimits,
)
from simpact.errors import ConfigError
from simpact.worlds.protocol import Execution, Verdict

INSTRUCTION = "Push the red box forward by about 10 cm without toppling it."


class ExampleWorld:
    """One red box, a fixed camera and a simulated gripper; the world frame's origin sits ``table_height_m``
    below the table top's plane only in the observation it reports (physics runs with the table at z = 0)."""

    instruction = INSTRUCTION

    def __init__(self, task: str = "push", seed: int = 0, table_height_m: float = 0.0):
        from simpact.sim.mujoco.simulator import MujocoSimulator

        if task != "push":
            raise ConfigError(f"the example world has one task, 'push', not {task!r}")
        rng = np.random.default_rng(seed)
        box = RigidObject(
            name="red_box",
            shape="box",
            size_m=(0.06, 0.06, 0.06),
            rgba=(0.85, 0.1, 0.1, 1.0),
            pose=Pose.from_xyz_rpy((float(rng.uniform(0.4, 0.46)), float(rng.uniform(-0.05, 0.05)), 0.03)),
        )
        K = CameraIntrinsics(fx=520.0, fy=520.0, cx=320.0, cy=240.0, width=640, height=480)
        cam = CameraSpec.look_at((1.05, 0.0, 0.6), (0.5, 0.0, 0.0), K, name="front")
        self.scene = SceneSpec(
            objects=(box,),
            cameras=(cam,),
            gripper=GripperSpec(
                start=Pose(position=(0.3, 0.0, 0.25), quat_wxyz=(0.0, 1.0, 0.0, 0.0)), start_width_m=0.08
            ),
        )
        self.T_world_sim = geo.make_transform(np.eye(3), np.array([0.0, 0.0, table_height_m]))
        self.sim = MujocoSimulator(self.scene)
        self.state = self.sim.initial_state()
        self.start_x = box.pose.position[0]

    def _to_world(self, pose: Pose) -> Pose:
        return Pose.from_matrix(self.T_world_sim @ pose.as_matrix())

    def observe(self) -> Observation:
        self.sim.set_state(self.state)
        cam = self.scene.cameras[0]
        r = self.sim.renderer(cam.intrinsics.width, cam.intrinsics.height)
        rgb, depth = r.rgb(self.sim.data, cam.name), r.depth(self.sim.data, cam.name)
        snap = self.sim.snapshot(0)
        grip = GripperState(
            pose=self._to_world(Pose(position=tuple(snap.gripper_position_m), quat_wxyz=tuple(snap.gripper_quat_wxyz))),
            width_m=snap.gripper_width_m,
        )
        z0 = float(self.T_world_sim[2, 3])
        ws = self.scene.workspace
        return Observation(
            rgb=rgb,
            depth_m=depth,
            camera=CameraSpec.from_matrix(cam.intrinsics, self.T_world_sim @ cam.T, cam.name),
            instruction=self.instruction,
            gripper=grip,
            workspace=WorkspaceLimits(x=ws.x, y=ws.y, z=(ws.z[0] + z0, ws.z[1] + z0)),
        )

    def execute(self, waypoints: Sequence[Waypoint]) -> Execution:
        t0 = time.perf_counter()
        T_sim_world = geo.invert_transform(self.T_world_sim)
        wps = [w.model_copy(update={"pose": Pose.from_matrix(T_sim_world @ w.pose.as_matrix())}) for w in waypoints]
        bad = next((v for w in wps if (v := self.scene.workspace.violation(w.pose.position))), None)
        if bad:  # a world refuses what it cannot reach, before moving
            return Execution(self.observe(), time.perf_counter() - t0, failure=f"waypoint outside the workspace: {bad}")
        ro = self.sim.rollout(self.state, wps)
        if ro.final_state is not None:
            self.state = ro.final_state
        return Execution(
            self.observe(), time.perf_counter() - t0, failure=None if ro.ok else ro.failure, verdict=self.verdict()
        )

    def verdict(self) -> Verdict:
        self.sim.set_state(self.state)
        o = self.sim.snapshot(0).objects["red_box"]
        dx = float(o.position_m[0] - self.start_x)
        tilt = float(np.degrees(geo.tilt_angle(np.asarray(o.quat_wxyz))))
        ok = dx >= 0.05 and tilt < 15.0
        return Verdict(
            ok, f"the box moved {dx * 100:.1f} cm forward, tilt {tilt:.0f} deg", {"dx_m": dx, "tilt_deg": tilt}
        )

    def close(self) -> None:
        self.sim.close()

    def __enter__(self) -> ExampleWorld:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def make_example(task: str, seed: int = 0, **options) -> ExampleWorld:
    return ExampleWorld(task, seed, **options)


make_example.tasks = lambda: ["push"]  # type: ignore[attr-defined]
