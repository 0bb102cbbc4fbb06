"""Tiny synthetic RGB-D tabletop scenes rendered with MuJoCo (EGL), for the perception tests.

A scene is a list of ``Prim`` (box, cylinder, sphere) resting on a grey table whose top is z = 0; the camera
is an OpenCV-convention ``CameraSpec`` looking at the table. Depth comes back in metres.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from simpact.core import geometry as geo
from simpact.core.observation import Observation
from simpact.core.types import CameraIntrinsics, CameraSpec, GripperState, Pose

os.environ.setdefault("MUJOCO_GL", "egl")


@dataclass(frozen=True)
class Prim:
    kind: str  # "box" | "cylinder" | "sphere"
    size_m: tuple[float, float, float]  # full extents (box), (d, d, h) cylinder, (d, d, d) sphere
    xy_m: tuple[float, float]
    yaw_rad: float = 0.0
    rgb: tuple[float, float, float] = (0.8, 0.2, 0.2)
    z_m: float | None = None  # centre height; default rests on the table


def default_camera(width: int = 320, height: int = 240) -> CameraSpec:
    K = CameraIntrinsics.from_fovy(55.0, width, height)
    return CameraSpec.look_at(eye=(0.05, 0.0, 0.55), target=(0.5, 0.0, 0.0), intrinsics=K)


def render(
    prims: list[Prim], camera: CameraSpec | None = None, instruction: str = "Push the red box.", table_z_m: float = 0.0
) -> Observation:
    import mujoco

    camera = camera or default_camera()
    K = camera.intrinsics
    spec = mujoco.MjSpec()
    spec.visual.quality.offsamples = 0
    spec.visual.global_.offwidth = max(640, K.width)
    spec.visual.global_.offheight = max(480, K.height)
    spec.visual.map.znear = 0.01
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.45, 0.45, 0.45]
    world = spec.worldbody
    world.add_light(pos=[0.4, 0.0, 2.0], dir=[0, 0, -1], diffuse=[0.7, 0.7, 0.7])
    world.add_geom(
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[1.0, 1.0, 0.02],
        pos=[0.5, 0.0, table_z_m - 0.02],
        rgba=[0.45, 0.45, 0.47, 1],
    )
    for p in prims:
        sx, sy, sz = p.size_m
        if p.kind == "box":
            t, size, zc = mujoco.mjtGeom.mjGEOM_BOX, [sx / 2, sy / 2, sz / 2], sz / 2
        elif p.kind == "cylinder":
            t, size, zc = mujoco.mjtGeom.mjGEOM_CYLINDER, [sx / 2, sz / 2, 0], sz / 2
        else:
            t, size, zc = mujoco.mjtGeom.mjGEOM_SPHERE, [sx / 2, 0, 0], sx / 2
        z = table_z_m + zc if p.z_m is None else p.z_m
        world.add_geom(
            type=t, size=size, pos=[p.xy_m[0], p.xy_m[1], z], quat=list(geo.yaw_quat(p.yaw_rad)), rgba=[*p.rgb, 1.0]
        )
    T = camera.T
    R_mj = T[:3, :3] @ np.diag([1.0, -1.0, -1.0])  # MuJoCo cameras look down -z with y up
    world.add_camera(name="cam", pos=list(T[:3, 3]), quat=list(geo.matrix_to_quat(R_mj)), fovy=K.fovy_deg)
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    r = mujoco.Renderer(model, height=K.height, width=K.width)
    try:
        r.update_scene(data, camera="cam")
        r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        rgb = r.render().copy()
        r.enable_depth_rendering()
        r.update_scene(data, camera="cam")
        depth = r.render().copy().astype(np.float32)
    finally:
        r.close()
    depth[depth > 5.0] = 0.0
    gripper = GripperState(pose=Pose(position=(0.35, 0.0, 0.25), quat_wxyz=(0.0, 1.0, 0.0, 0.0)), width_m=0.08)
    return Observation(rgb=rgb, depth_m=depth, camera=camera, instruction=instruction, gripper=gripper)
