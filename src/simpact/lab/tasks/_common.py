"""Pieces shared by the task worlds: distractors, placement without overlap, and waypoint helpers."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from simpact.core import geometry as geo
from simpact.core.scene import DOWNWARD_QUAT_WXYZ, RigidObject
from simpact.core.types import Pose, Waypoint

# Colours of distractors are chosen away from every task colour name (white, pink, blue, red, brown, orange,
# purple), so "the pink bowl" never matches a distractor by colour alone.
DISTRACTOR_COLOURS = {
    "green": (0.2, 0.65, 0.25, 1.0),
    "yellow": (0.95, 0.85, 0.15, 1.0),
    "teal": (0.1, 0.6, 0.6, 1.0),
    "grey": (0.45, 0.45, 0.48, 1.0),
    "lime": (0.6, 0.85, 0.2, 1.0),
}


def down_quat(yaw: float = 0.0) -> tuple[float, float, float, float]:
    """The TCP pointing down, turned by ``yaw`` about the world z axis (w, x, y, z)."""
    return tuple(geo.quat_multiply(geo.yaw_quat(yaw), np.array(DOWNWARD_QUAT_WXYZ)))


def wp(pos, width: float, duration: float, yaw: float = 0.0) -> Waypoint:
    return Waypoint(
        pose=Pose(position=tuple(float(v) for v in pos), quat_wxyz=down_quat(yaw)),
        gripper_width_m=float(np.clip(width, 0.0, 0.1)),
        duration_s=float(duration),
    )


def free_spot(
    rng: np.random.Generator,
    occupied: Sequence[tuple[float, ...]],
    radius: float,
    x_range=(0.3, 0.7),
    y_range=(-0.3, 0.3),
    tries: int = 200,
) -> tuple[float, float] | None:
    """A random (x, y) whose disc of ``radius`` clears every occupied (x, y, r) disc."""
    for _ in range(tries):
        x, y = rng.uniform(*x_range), rng.uniform(*y_range)
        if all(np.hypot(x - ox, y - oy) > radius + r + 0.02 for ox, oy, r in occupied):
            return float(x), float(y)
    return None


def distractors(
    rng: np.random.Generator,
    occupied: Sequence[tuple[float, ...]],
    n: int | None = None,
    x_range=(0.3, 0.7),
    y_range=(-0.3, 0.3),
) -> list[RigidObject]:
    """One to three small objects (cups, blocks, balls) the planner must ignore."""
    n = int(rng.integers(1, 4)) if n is None else n
    out = []
    taken = list(occupied)
    names = list(DISTRACTOR_COLOURS)
    rng.shuffle(names)
    for i in range(n):
        kind = rng.choice(["cylinder", "box", "sphere"])
        if kind == "cylinder":
            size = (rng.uniform(0.05, 0.07),) * 2 + (rng.uniform(0.06, 0.1),)
        elif kind == "box":
            size = (rng.uniform(0.04, 0.06), rng.uniform(0.04, 0.06), rng.uniform(0.03, 0.06))
        else:
            size = (rng.uniform(0.04, 0.06),) * 3
        r = float(np.hypot(size[0], size[1]) / 2)
        spot = free_spot(rng, taken, r, x_range, y_range)
        if spot is None:
            continue
        taken.append((*spot, r))
        colour = names[i % len(names)]
        out.append(
            RigidObject(
                name=f"distractor_{i}_{colour}",
                shape=str(kind),
                size_m=size,
                pose=Pose.from_xyz_rpy((spot[0], spot[1], size[2] / 2), yaw=float(rng.uniform(0, np.pi))),
                mass_kg=float(rng.uniform(0.05, 0.3)),
                friction=float(rng.uniform(0.4, 0.8)),
                rgba=DISTRACTOR_COLOURS[colour],
            )
        )
    return out
