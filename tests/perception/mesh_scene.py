"""Objects that are not primitives, rendered with MuJoCo (EGL) on a grey table for the completion tests: a bottle
(a surface of revolution), an L-shaped bracket (concave in plan) and a cube whose top is another colour (the mask
of the cube's colour is then the one face towards the camera). Depth gets the lab's D435-like noise.

The world frame is a table frame (z = 0 on the table top, the robot base at the origin facing +x). Each mesh is
built here from its dimensions, independently of simpact's completion, and ``truth`` holds it in the world frame.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from simpact.core import geometry as geo
from simpact.core.observation import Observation
from simpact.core.types import CameraIntrinsics, CameraSpec, GripperState, Pose

os.environ.setdefault("MUJOCO_GL", "egl")

# A wine-bottle-like profile: (radius, height) in metres, from the base to the top of the neck.
BOTTLE_PROFILE_M = ((0.034, 0.0), (0.034, 0.13), (0.027, 0.155), (0.015, 0.175), (0.014, 0.225))
BRACKET_ARMS_M = (0.12, 0.09)  # outer lengths of the two arms
BRACKET_WIDTH_M, BRACKET_HEIGHT_M = 0.035, 0.05  # each arm's width, the bracket's height


def bottle_mesh():
    """A closed bottle of revolution (trimesh), base centred at the origin."""
    import trimesh

    prof = np.array(BOTTLE_PROFILE_M)
    outline = np.vstack([[0.0, 0.0], prof, [0.0, prof[-1, 1]]])
    return trimesh.creation.revolve(outline, sections=64)


def bracket_mesh():
    """A closed L-shaped prism (trimesh): arms along +x and +y from the corner, base at z = 0, centred on its
    bounding box in x and y."""
    import trimesh

    a, b = BRACKET_ARMS_M
    w, h = BRACKET_WIDTH_M, BRACKET_HEIGHT_M
    outline = np.array([(0, 0), (a, 0), (a, w), (w, w), (w, b), (0, b)], float) - [a / 2, b / 2]
    n = len(outline)
    V = np.vstack([np.column_stack([outline, np.zeros(n)]), np.column_stack([outline, np.full(n, h)])])
    # The L as four triangles (a fan from its inner corner 3 covers it without overlap).
    cap = [(3, 0, 1), (3, 1, 2), (3, 4, 5), (3, 5, 0)]
    F = [(i + n, j + n, k + n) for i, j, k in cap] + [(i, k, j) for i, j, k in cap]
    for i in range(n):
        j = (i + 1) % n
        F += [(i, j, j + n), (i, j + n, i + n)]
    mesh = trimesh.Trimesh(V, np.array(F), process=True)
    mesh.fix_normals()
    return mesh


@dataclass(frozen=True)
class Placed:
    name: str
    mesh: object  # trimesh in its own frame (see the mesh builders)
    xy_m: tuple[float, float]
    yaw_rad: float
    rgb: tuple[float, float, float]

    def world_mesh(self):
        m = self.mesh.copy()
        m.apply_transform(geo.make_transform(geo.rpy_to_matrix(0, 0, self.yaw_rad), np.array([*self.xy_m, 0.0])))
        return m


def camera(eye=(0.95, -0.4, 0.62), target=(0.45, 0.0, 0.04), width: int = 640, height: int = 480) -> CameraSpec:
    K = CameraIntrinsics(fx=605.0, fy=605.0, cx=width / 2, cy=height / 2, width=width, height=height)
    return CameraSpec.look_at(eye=eye, target=target, intrinsics=K)


def render_objects(
    placed: list[Placed],
    cubes: list[tuple[str, float, tuple[float, float], float, tuple[float, float, float]]] = (),  # type: ignore[assignment]
    cam: CameraSpec | None = None,
    noise_seed: int | None = 0,
    instruction: str = "Pick up the object.",
) -> Observation:
    """Render the meshes ``placed`` and cubes (name, edge, xy, yaw, rgb; each with a white top) on a grey table."""
    import mujoco

    cam = cam or camera()
    K = cam.intrinsics
    spec = mujoco.MjSpec()
    spec.visual.quality.offsamples = 0
    spec.visual.global_.offwidth = max(640, K.width)
    spec.visual.global_.offheight = max(480, K.height)
    spec.visual.map.znear = 0.01
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.45, 0.45, 0.45]
    world = spec.worldbody
    world.add_light(pos=[0.5, 0.1, 2.0], dir=[0, 0, -1], diffuse=[0.7, 0.7, 0.7])
    box = mujoco.mjtGeom.mjGEOM_BOX
    world.add_geom(type=box, size=[0.7, 0.6, 0.02], pos=[0.5, 0.0, -0.02], rgba=[0.45, 0.45, 0.47, 1])
    for i, p in enumerate(placed):
        m = p.world_mesh()
        spec.add_mesh(name=f"m{i}", uservert=np.asarray(m.vertices).ravel().tolist(), userface=m.faces.ravel().tolist())
        world.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"m{i}", rgba=[*p.rgb, 1.0])
    for _, edge, xy, yaw, rgb in cubes:
        q = list(geo.yaw_quat(yaw))
        top = 0.002  # a white lid: the cube's own colour is then its sides only
        world.add_geom(
            type=box, size=[edge / 2] * 2 + [(edge - top) / 2], pos=[*xy, (edge - top) / 2], quat=q, rgba=[*rgb, 1]
        )
        world.add_geom(
            type=box, size=[edge / 2, edge / 2, top / 2], pos=[*xy, edge - top / 2], quat=q, rgba=[1, 1, 1, 1]
        )
    T = cam.T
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
    if noise_seed is not None:
        from simpact.lab.camera import add_depth_noise

        depth = add_depth_noise(depth, np.random.default_rng(noise_seed))
    # The gripper parked high over the robot's base, out of the way.
    gripper = GripperState(pose=Pose(position=(0.2, 0.0, 0.45), quat_wxyz=(0.0, 1.0, 0.0, 0.0)), width_m=0.08)
    return Observation(rgb=rgb, depth_m=depth, camera=cam, instruction=instruction, gripper=gripper, robot_base=Pose())
