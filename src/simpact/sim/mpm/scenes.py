"""Reference MPM scenes and plans (the dough squeeze and the bean sweep) used by tests and benchmarks.

These are the planner-side scenes at the default resolution (4 mm particle spacing, 8 mm grid cells); the
lab builds its own ground-truth worlds independently.
"""

from __future__ import annotations

import math

import numpy as np

from simpact.core import geometry as geo
from simpact.core.scene import (
    DOWNWARD_QUAT_WXYZ,
    DeformableObject,
    GripperSpec,
    Material,
    RigidObject,
    SceneSpec,
)
from simpact.core.types import Pose, Waypoint

PLAY_DOH = Material(
    model="plasticine",
    youngs_modulus_pa=2.0e5,
    poisson_ratio=0.3,
    density_kg_m3=1400.0,
    yield_stress_pa=2.0e3,
    friction=0.6,
)
COFFEE_BEANS = Material(
    model="sand", youngs_modulus_pa=1.0e5, poisson_ratio=0.3, density_kg_m3=700.0, friction_angle_deg=30.0, friction=0.4
)


def block_particles(
    center_xy_m, size_m, spacing_m: float, z0_m: float = 0.0, jitter: float = 0.0, seed: int = 0
) -> np.ndarray:
    """Particles (N, 3) filling a box of ``size_m`` (x, y, z) resting on z = z0, one per cubic cell of side
    ``spacing_m`` (cell centres), optionally jittered by ``jitter * spacing`` (seeded)."""
    n = [max(1, int(round(s / spacing_m))) for s in size_m]
    axes = [(np.arange(k) + 0.5) * spacing_m - k * spacing_m / 2 for k in n]
    g = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    g[:, 2] += n[2] * spacing_m / 2 + z0_m
    g[:, :2] += np.asarray(center_xy_m, float)
    if jitter > 0:
        g += np.random.default_rng(seed).uniform(-jitter, jitter, g.shape) * spacing_m
    return g


def _tcp_quat(yaw_rad: float) -> tuple[float, float, float, float]:
    """Fingers down, then turned by ``yaw_rad`` about world z (the jaws open along world (sin, -cos) yaw)."""
    q = geo.quat_multiply(geo.yaw_quat(yaw_rad), np.array(DOWNWARD_QUAT_WXYZ))
    return tuple(geo.quat_normalize(q))


def dough_scene(
    center_xy_m=(0.5, 0.0),
    size_m=(0.07, 0.04, 0.03),
    spacing_m: float = 0.004,
    material: Material = PLAY_DOH,
    seed: int = 0,
) -> SceneSpec:
    """An elongated Play-Doh block on the table and the paddle tool above it."""
    P = block_particles(center_xy_m, size_m, spacing_m, jitter=0.1, seed=seed)
    dough = DeformableObject(
        name="dough",
        solver="mpm",
        particles_m=tuple(map(tuple, P)),
        radius_m=spacing_m / 2,
        material=material,
        rgba=(0.95, 0.8, 0.2, 1.0),
    )
    start = Pose(position=(center_xy_m[0], center_xy_m[1], 0.15), quat_wxyz=_tcp_quat(0.0))
    return SceneSpec(deformables=(dough,), gripper=GripperSpec(start=start, tool="paddle"))


def dough_squeeze_plan(
    center_xy_m=(0.5, 0.0), target_width_m: float = 0.05, height_m: float = 0.03, duration_s: float = 1.0
) -> list[Waypoint]:
    """Two perpendicular squeezes with the paddle: along world x to ``target_width_m``, then along world y."""
    cx, cy = center_xy_m
    above, low = height_m + 0.05, 0.0095  # paddle bottom 0.5 mm below the table top
    out: list[Waypoint] = []
    for yaw in (math.pi / 2, 0.0):
        q = _tcp_quat(yaw)

        def wp(z, w, q=q):
            return Waypoint(pose=Pose(position=(cx, cy, z), quat_wxyz=q), gripper_width_m=w, duration_s=duration_s)

        out += [wp(above, 0.1), wp(low, 0.1), wp(low, target_width_m), wp(low, 0.1), wp(above, 0.1)]
    return out


def sweeping_scene(
    beans_center_xy_m=(0.5, 0.06),
    beans_size_m=(0.08, 0.06, 0.015),
    box_center_xy_m=(0.5, -0.1),
    box_size_m=(0.14, 0.1, 0.01),
    spacing_m: float = 0.004,
    material: Material = COFFEE_BEANS,
    seed: int = 0,
) -> SceneSpec:
    """A patch of coffee beans (sand) beside a low purple box (an open-top tray) and the paddle tool."""
    P = block_particles(beans_center_xy_m, beans_size_m, spacing_m, jitter=0.1, seed=seed)
    beans = DeformableObject(
        name="beans",
        solver="mpm",
        particles_m=tuple(map(tuple, P)),
        radius_m=spacing_m / 2,
        material=material,
        rgba=(0.35, 0.2, 0.1, 1.0),
    )
    box = RigidObject(
        name="purple_box",
        shape="box",
        size_m=box_size_m,
        wall_thickness_m=0.004,
        fixed=True,
        pose=Pose(position=(box_center_xy_m[0], box_center_xy_m[1], box_size_m[2] / 2)),
        rgba=(0.5, 0.2, 0.7, 1.0),
    )
    start = Pose(position=(beans_center_xy_m[0], beans_center_xy_m[1] + 0.08, 0.12), quat_wxyz=_tcp_quat(0.0))
    return SceneSpec(objects=(box,), deformables=(beans,), gripper=GripperSpec(start=start, tool="paddle"))


def sweep_plan(
    beans_center_xy_m=(0.5, 0.06),
    beans_size_m=(0.08, 0.06, 0.015),
    box_center_xy_m=(0.5, -0.1),
    box_size_y_m: float = 0.1,
    wall_height_m: float = 0.01,
    duration_s: float = 1.0,
    stroke_offsets_x_m: tuple[float, ...] = (0.0, -0.03, 0.03),
) -> list[Waypoint]:
    """Overlapping strokes with the closed paddle (8 cm wide along x): each lowers behind the beans, pushes
    them along -y up to the box's near wall, rises over it while pushing on, and lifts. The first stroke is
    centred on the beans; the side strokes (offsets along x) collect what spilled around the paddle's ends."""
    y_behind = beans_center_xy_m[1] + beans_size_m[1] / 2 + 0.015
    y_wall = box_center_xy_m[1] + box_size_y_m / 2 + 0.012
    y_end = box_center_xy_m[1]
    q = _tcp_quat(0.0)
    z_push, z_up = 0.0095, 0.06

    def wp(x, y, z, d=duration_s):
        return Waypoint(pose=Pose(position=(x, y, z), quat_wxyz=q), gripper_width_m=0.0, duration_s=d)

    out: list[Waypoint] = []
    for dx in stroke_offsets_x_m:
        x = beans_center_xy_m[0] + dx
        out += [
            wp(x, y_behind, z_up),
            wp(x, y_behind, z_push),
            wp(x, y_wall, z_push, d=2 * duration_s),
            wp(x, y_end, z_push + wall_height_m),
            wp(x, y_end, z_up),
        ]
    return out
