"""A third-party-looking RGB-D scene rendered with MuJoCo (EGL), for the perception tests: a wood-grain table,
two open bins (floor and four walls) with a red soda can in one and a yellow block in the other, and a red arm
(capsules from a pedestal at the robot base, up and over, down to a dark hand with two jaws) hanging above the
table, with the proprioceptive gripper pose at the arm's end.

The world frame is a table frame (z = 0 on the table top, the robot base at the origin facing +x). Depth gets
the lab's D435-like noise when a seed is given. ``BinScene.robot_mask`` is the arm's own pixels (a segmentation
render), so a test can check that no perceived object lies on the robot.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from simpact.core import geometry as geo
from simpact.core.observation import Observation
from simpact.core.types import CameraIntrinsics, CameraSpec, GripperState, Pose, WorkspaceLimits

os.environ.setdefault("MUJOCO_GL", "egl")

CAN_D_M, CAN_H_M = 0.066, 0.122  # a 330 ml soda can
BIN_OUTER_M = (0.17, 0.17, 0.08)  # outer length, width, height
BIN_WALL_M = 0.006


@dataclass(frozen=True)
class BinSpec:
    name: str
    centre_xy_m: tuple[float, float]
    floor_m: float  # the floor's thickness: its top is the support of what lies in the bin
    rgb: tuple[float, float, float]


@dataclass(frozen=True)
class Item:
    name: str
    kind: str  # "cylinder" | "box"
    size_m: tuple[float, float, float]  # full extents; a cylinder's (d, d, h)
    xy_m: tuple[float, float]
    rgb: tuple[float, float, float]
    in_bin: str | None = None  # rests on that bin's floor, else on the table
    yaw_rad: float = 0.0
    label_rgb: tuple[float, float, float] | None = None  # a printed label round a cylinder's middle half
    wood: bool = False  # the wood grain, tinted by ``rgb``, instead of a flat colour
    z_m: float | None = None  # the centre's height when it does not rest on anything (held in the jaws)


@dataclass(frozen=True, eq=False)
class BinScene:
    observation: Observation
    items: dict[str, dict]  # name -> {"position_m", "size_m", "support_m", "bin"} (centre, full size, world)
    bins: dict[str, dict]  # name -> {"centre_xy_m", "outer_m", "floor_m"}
    robot_mask: np.ndarray  # (H, W) bool: the arm's, the hand's and the jaws' pixels
    extra: dict = field(default_factory=dict)


DEFAULT_BINS = (
    BinSpec("blue bin", (0.47, 0.12), 0.02, (0.2, 0.35, 0.75)),
    BinSpec("green bin", (0.47, -0.13), 0.03, (0.2, 0.6, 0.3)),
)
DEFAULT_ITEMS = (
    Item("red can", "cylinder", (CAN_D_M, CAN_D_M, CAN_H_M), (0.475, 0.115), (0.8, 0.08, 0.08), in_bin="blue bin"),
    Item("yellow block", "box", (0.05, 0.05, 0.05), (0.46, -0.125), (0.9, 0.75, 0.1), in_bin="green bin", yaw_rad=0.3),
)


def wood_texture(width: int = 512, height: int = 512, seed: int = 3) -> np.ndarray:
    """A procedural wood grain (H, W, 3) uint8: planks along x, each with its own tone, wavy grain lines and knots."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:height, 0:width].astype(float)
    plank_h = height / 6
    plank = np.floor(y / plank_h)
    tone = rng.uniform(0.75, 1.15, 7)[plank.astype(int)]
    phase = rng.uniform(0, 2 * np.pi, 7)[plank.astype(int)]
    warp = 6 * np.sin(x / 37.0 + phase) + 3 * np.sin(x / 11.0 + 2 * phase)
    grain = 0.5 + 0.5 * np.sin((y + warp) * 2 * np.pi / 9.0)
    grain = grain**3
    base = np.array([0.55, 0.36, 0.20])
    dark = np.array([0.33, 0.19, 0.09])
    img = (base[None, None] * (1 - grain[..., None]) + dark[None, None] * grain[..., None]) * tone[..., None]
    seams = np.mod(y, plank_h) < 2
    img[seams] *= 0.55
    img += rng.normal(0, 0.015, img.shape)
    return (np.clip(img, 0, 1) * 255).astype(np.uint8)


def tripod_camera(width: int = 640, height: int = 480) -> CameraSpec:
    K = CameraIntrinsics(fx=605.0, fy=605.0, cx=width / 2, cy=height / 2, width=width, height=height)
    return CameraSpec.look_at(eye=(1.15, -0.42, 0.78), target=(0.33, 0.04, 0.02), intrinsics=K)


@dataclass(frozen=True)
class ShelfSpec:
    """A shelf standing on the table: a board ``size_m`` (x, y, thickness) whose top is ``top_m`` above the table,
    on two side panels at its ends along y."""

    centre_xy_m: tuple[float, float]
    size_m: tuple[float, float, float]
    top_m: float
    rgb: tuple[float, float, float] = (0.85, 0.85, 0.82)


def render_bin_scene(
    bins=DEFAULT_BINS,
    items=DEFAULT_ITEMS,
    tcp_m=(0.36, 0.02, 0.2),
    width_m: float = 0.06,
    noise_seed: int | None = 0,
    camera: CameraSpec | None = None,
    instruction: str = "Pick up the red can from the blue bin.",
    stand_m: float | None = None,
    shelf: ShelfSpec | None = None,
    workspace: WorkspaceLimits | None = None,
    tcp_yaw_rad: float = 0.0,
) -> BinScene:
    """Render the scene (see the module docstring); ``tcp_m`` is the gripper's TCP (jaws pointing down, opening
    along world y turned by ``tcp_yaw_rad`` about z).

    ``stand_m``: no table; the bins stand on legs this tall over a wood-grain floor, so z = 0 is the bins' foot
    and the floor, the largest plane in view, is ``stand_m`` below. ``shelf``: a shelf on the table; an item
    with ``in_bin="shelf"`` rests on its board."""
    import mujoco

    from simpact.sim import gripper_geometry as gg

    camera = camera or tripod_camera()
    K = camera.intrinsics
    spec = mujoco.MjSpec()
    spec.visual.quality.offsamples = 0
    spec.visual.global_.offwidth = max(640, K.width)
    spec.visual.global_.offheight = max(480, K.height)
    spec.visual.map.znear = 0.01
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.45, 0.45, 0.45]
    tex_img = wood_texture()
    tex = spec.add_texture(
        name="wood", type=mujoco.mjtTexture.mjTEXTURE_2D, width=tex_img.shape[1], height=tex_img.shape[0], nchannel=3
    )
    tex.data = tex_img.tobytes()
    mat = spec.add_material(name="wood")
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "wood"
    mat.texrepeat = [2.0, 2.0]
    world = spec.worldbody
    world.add_light(pos=[0.6, 0.1, 2.0], dir=[0, 0, -1], diffuse=[0.7, 0.7, 0.7])
    box, cyl, cap = mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_CAPSULE
    if stand_m is None:
        world.add_geom(type=box, size=[0.65, 0.55, 0.02], pos=[0.5, 0.0, -0.02], material="wood", rgba=[1, 1, 1, 1])
    else:
        mat.texrepeat = [6.0, 6.0]
        world.add_geom(type=box, size=[2.0, 2.0, 0.02], pos=[0.5, 0.0, -stand_m - 0.02], material="wood")
        for b in bins:  # a steel leg under each corner
            for sx in (-1, 1):
                for sy in (-1, 1):
                    leg = [b.centre_xy_m[0] + sx * 0.07, b.centre_xy_m[1] + sy * 0.07, -stand_m / 2]
                    world.add_geom(type=box, size=[0.01, 0.01, stand_m / 2], pos=leg, rgba=[0.5, 0.5, 0.52, 1])
    floors = {b.name: b.floor_m for b in bins}
    if shelf is not None:
        (cx, cy), (sx, sy, t) = shelf.centre_xy_m, shelf.size_m
        rgba = [*shelf.rgb, 1.0]
        world.add_geom(type=box, size=[sx / 2, sy / 2, t / 2], pos=[cx, cy, shelf.top_m - t / 2], rgba=rgba)
        for side in (-1, 1):
            panel_h = shelf.top_m - t
            world.add_geom(
                type=box,
                size=[sx / 2, t / 2, panel_h / 2],
                pos=[cx, cy + side * (sy / 2 - t / 2), panel_h / 2],
                rgba=rgba,
            )
        floors["shelf"] = shelf.top_m
    bin_info = {}
    lx, ly, hz = BIN_OUTER_M
    w = BIN_WALL_M
    for b in bins:
        cx, cy = b.centre_xy_m
        rgba = [*b.rgb, 1.0]
        world.add_geom(type=box, size=[lx / 2, ly / 2, b.floor_m / 2], pos=[cx, cy, b.floor_m / 2], rgba=rgba)
        for s in (-1, 1):
            world.add_geom(type=box, size=[w / 2, ly / 2, hz / 2], pos=[cx + s * (lx - w) / 2, cy, hz / 2], rgba=rgba)
            world.add_geom(
                type=box, size=[lx / 2 - w, w / 2, hz / 2], pos=[cx, cy + s * (ly - w) / 2, hz / 2], rgba=rgba
            )
        bin_info[b.name] = {"centre_xy_m": b.centre_xy_m, "outer_m": BIN_OUTER_M, "floor_m": b.floor_m}
    truth = {}
    for it in items:
        z0 = floors[it.in_bin] if it.in_bin else 0.0
        sx, sy, sz = it.size_m
        pos = [it.xy_m[0], it.xy_m[1], z0 + sz / 2 if it.z_m is None else it.z_m]
        look = {"material": "wood", "rgba": [*it.rgb, 1.0]} if it.wood else {"rgba": [*it.rgb, 1.0]}
        if it.kind == "cylinder":
            world.add_geom(type=cyl, size=[sx / 2, sz / 2, 0], pos=pos, **look)
            if it.label_rgb is not None:  # 0.5 mm proud of the can, over its middle half
                world.add_geom(type=cyl, size=[sx / 2 + 0.0005, sz / 4, 0], pos=pos, rgba=[*it.label_rgb, 1.0])
        else:
            quat = list(geo.yaw_quat(it.yaw_rad))
            world.add_geom(type=box, size=[sx / 2, sy / 2, sz / 2], pos=pos, quat=quat, **look)
        truth[it.name] = {"position_m": tuple(pos), "size_m": it.size_m, "support_m": z0, "bin": it.in_bin}
    # The robot, as one body so that a segmentation render gives its pixels: a pedestal at the base, then links
    # up and over to the wrist above the hand. Red like a Sawyer; nothing of it touches the table but the pedestal.
    robot = world.add_body(name="robot")
    red, dark, light = [0.72, 0.08, 0.07, 1.0], [0.12, 0.12, 0.13, 1.0], [0.85, 0.85, 0.85, 1.0]
    tcp = np.asarray(tcp_m, float)
    quat = tuple(float(v) for v in geo.quat_multiply(geo.yaw_quat(tcp_yaw_rad), np.array([0.0, 1.0, 0.0, 0.0])))
    R = geo.quat_to_matrix(np.asarray(quat))
    palm_c = tcp + R @ np.array([0.0, 0.0, gg.PALM_Z_CENTER_M])
    robot.add_geom(type=box, size=list(gg.PALM_HALF_EXTENTS_M), pos=list(palm_c), quat=list(quat), rgba=dark)
    for fb in gg.finger_boxes(tcp, quat, width_m):
        robot.add_geom(type=box, size=list(fb.half_extents_m), pos=list(fb.center_m), quat=list(quat), rgba=light)
    wrist = palm_c + np.array([0.0, 0.0, gg.PALM_HALF_EXTENTS_M[2]])
    joints = [
        np.array([0.0, 0.0, 0.0 if stand_m is None else -stand_m]),
        np.array([0.0, 0.0, 0.42]),
        np.array([0.2, 0.05, 0.55]),
        np.array([wrist[0] - 0.06, wrist[1] + 0.02, wrist[2] + 0.18]),
        wrist + np.array([0.0, 0.0, 0.05]),
    ]
    radii = [0.06, 0.045, 0.04, 0.035]
    for a, b, r in zip(joints[:-1], joints[1:], radii, strict=True):
        robot.add_geom(type=cap, fromto=[*a, *b], size=[r, 0, 0], rgba=red)
    robot.add_geom(type=cyl, size=[0.03, 0.025, 0], pos=list(wrist + np.array([0.0, 0.0, 0.025])), rgba=dark)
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
        r.disable_depth_rendering()
        r.enable_segmentation_rendering()
        r.update_scene(data, camera="cam")
        seg = r.render().copy()
    finally:
        r.close()
    robot_id = model.body("robot").id
    geom_body = model.geom_bodyid
    ids = seg[..., 0]
    robot_mask = (
        (ids >= 0)
        & (seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM))
        & (geom_body[np.clip(ids, 0, model.ngeom - 1)] == robot_id)
    )
    depth[depth > 5.0] = 0.0
    if noise_seed is not None:
        from simpact.lab.camera import add_depth_noise

        depth = add_depth_noise(depth, np.random.default_rng(noise_seed))
    gripper = GripperState(pose=Pose(position=tuple(float(v) for v in tcp), quat_wxyz=quat), width_m=width_m)
    obs = Observation(
        rgb=rgb,
        depth_m=depth,
        camera=camera,
        instruction=instruction,
        gripper=gripper,
        robot_base=Pose(),
        workspace=workspace or WorkspaceLimits(),
    )
    return BinScene(obs, truth, bin_info, robot_mask)
