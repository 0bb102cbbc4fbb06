"""``RopeConfig``: the projective-dynamics rope's solver settings, validated once."""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field


class RopeConfig(BaseModel):
    """Solver settings for the projective-dynamics rope (SI units)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    dt_s: Annotated[float, Field(gt=0, le=0.05)] = 0.004
    iterations: Annotated[int, Field(ge=1, le=200)] = 8
    stretch_scale: Annotated[float, Field(gt=0)] = 1.0  # multiplies E A / l
    bending_scale: Annotated[float, Field(ge=0)] = 1.0  # multiplies E I / l^3
    damping_per_s: Annotated[float, Field(ge=0)] = 1.0  # velocity decay rate, plus the material's
    gravity_m_s2: tuple[float, float, float] | None = None  # None: the scene's gravity
    grasp_margin_m: Annotated[float, Field(ge=0)] = 0.002  # closing below 2 r + this grasps
    release_margin_m: Annotated[float, Field(ge=0)] = 0.004  # opening beyond 2 r + this releases
    static_obstacles: bool = True  # box-shaped rigid objects push the rope out (they never move)
    press_under_objects: bool = True  # a rigid object resting on rope particles presses them with its weight
    settle_s: Annotated[float, Field(ge=0)] = 0.25  # extra time after the last waypoint, gripper held
    voxel_m: Annotated[float, Field(gt=0)] = 0.02  # keypoint voxel size in snapshots
    max_stretch_ratio: Annotated[float, Field(gt=1)] = 1.5  # divergence: an edge longer than this x rest
    max_speed_m_s: Annotated[float, Field(gt=0)] = 20.0  # divergence: a particle faster than this
    domain_margin_m: Annotated[float, Field(gt=0)] = 2.0  # divergence: farther than this beyond the table
    check_every: Annotated[int, Field(ge=1)] = 5  # divergence check period in steps
