"""``SceneSpec``: everything a simulator needs to build a scene, as validated, JSON-serializable data.

Produced by perception (from an RGB-D observation) or by hand; consumed by every simulator.
The world frame has z up and the table top at z = 0. Sizes are full extents in metres.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import Field, model_validator

from simpact.core.types import (
    GRIPPER_MAX_WIDTH_M,
    CameraSpec,
    Finite,
    Frozen,
    Pose,
    Vec3,
    WorkspaceLimits,
)
from simpact.errors import ConfigError

Positive = Annotated[float, Field(gt=0)]
RGBA = tuple[float, float, float, float]

# The default TCP orientation points the fingers straight down (gripper z axis = -world z),
# a half turn about world x. Fingers open along the gripper's y axis.
DOWNWARD_QUAT_WXYZ = (0.0, 1.0, 0.0, 0.0)


class Table(Frozen):
    """A static table whose top surface is the plane z = 0."""

    size_xy_m: tuple[Positive, Positive] = (1.2, 1.0)
    center_xy_m: tuple[Finite, Finite] = (0.5, 0.0)
    thickness_m: Positive = 0.04
    friction: Annotated[float, Field(gt=0, le=5)] = 0.6  # only for bodies without a coefficient (docs/contacts.md)
    rgba: RGBA = (0.55, 0.45, 0.35, 1.0)


class ContainerSpec(Frozen):
    """An open-top container's measured geometry (a tray, or a dustpan: a tray open on one side, with a ramp up to
    its floor and guide wings flaring out of the opening), in its object's body frame (z up, at the tray's
    bounding-box centre). Lengths in metres, angles in degrees.

    ``open_side`` is the body-frame axis the opening (the mouth) faces, None for a tray walled on all four sides.
    ``floor_height_m`` is the floor's top above the object's bottom (the table). ``ramp_length_m`` is the ramp's
    run in front of the mouth, from its foot on the table to the floor's edge. The wings start at the ends of the
    side walls at the mouth; ``wing_angle_deg`` is their outward flare from straight out of the mouth (0: the side
    walls continued, positive: spreading apart), ``wing_length_m`` their length from the wall's end (both the mean
    over the ``wing_count`` wings seen). Descriptive: simulators build the body from its mesh or convex parts.
    """

    open_side: Literal["+x", "-x", "+y", "-y"] | None = None
    wall_thickness_m: Positive
    floor_height_m: Annotated[float, Field(ge=0)] = 0.0
    ramp_length_m: Annotated[float, Field(ge=0)] = 0.0
    wing_count: Annotated[int, Field(ge=0, le=2)] = 0
    wing_length_m: Annotated[float, Field(ge=0)] = 0.0
    wing_angle_deg: Annotated[float, Field(gt=-90, lt=90)] | None = None

    @model_validator(mode="after")
    def _check(self) -> ContainerSpec:
        if self.open_side is None and (self.ramp_length_m > 0 or self.wing_count > 0):
            raise ValueError("a container closed on all sides (open_side None) has no ramp and no wings")
        if (self.wing_count > 0) != (self.wing_angle_deg is not None) or (self.wing_count == 0) != (
            self.wing_length_m == 0
        ):
            raise ValueError("wing_length_m and wing_angle_deg are set exactly when wing_count > 0")
        return self

    @property
    def open_axis_obj(self) -> tuple[float, float, float] | None:
        """The unit vector (body frame) the opening faces, or None."""
        if self.open_side is None:
            return None
        v = [0.0, 0.0, 0.0]
        v["xy".index(self.open_side[1])] = 1.0 if self.open_side[0] == "+" else -1.0
        return (v[0], v[1], v[2])


class RigidObject(Frozen):
    """A rigid body.

    ``size_m`` means, per shape: box (x, y, z) extents; cylinder (diameter, diameter, height);
    sphere (d, d, d); bowl (outer diameter, outer diameter, height); mesh: the mesh's own extents after
    scaling, or for a container built from ``convex_parts`` (an open box, a dustpan) its tray's extents. The body
    frame sits at the shape's geometric centre, z up for cylinders and bowls. ``com_offset_m`` is the centre of
    mass in the body frame. ``container`` (optional) describes an open container's opening, floor, ramp and wings.
    """

    name: str = Field(pattern=r"^[A-Za-z0-9_\-]+$")
    shape: Literal["box", "cylinder", "sphere", "bowl", "mesh"]
    size_m: tuple[Positive, Positive, Positive]
    pose: Pose
    mass_kg: Annotated[float, Field(gt=0, le=50)] = 0.2
    friction: Annotated[float, Field(gt=0, le=5)] = 0.5  # Coulomb, against the table (Q2; docs/contacts.md)
    com_offset_m: Vec3 = (0.0, 0.0, 0.0)
    wall_thickness_m: Annotated[float, Field(gt=0)] = 0.006  # bowls only
    mesh_file: str | None = None  # meshes only; relative to the scene file's folder
    convex_parts: tuple[str, ...] = ()  # optional precomputed convex decomposition (mesh files)
    fixed: bool = False  # welded to the world (a heavy support that cannot move)
    rgba: RGBA = (0.8, 0.8, 0.8, 1.0)
    container: ContainerSpec | None = None

    @model_validator(mode="after")
    def _check(self) -> RigidObject:
        if self.shape == "mesh" and not self.mesh_file:
            raise ValueError(f"object '{self.name}': shape 'mesh' needs mesh_file")
        if self.shape == "bowl" and 2 * self.wall_thickness_m >= min(self.size_m[0], self.size_m[2]):
            raise ValueError(f"object '{self.name}': bowl wall thickness is larger than the bowl")
        c = self.container
        if c is not None and (2 * c.wall_thickness_m >= min(self.size_m[:2]) or c.floor_height_m >= self.size_m[2]):
            raise ValueError(f"object '{self.name}': container walls or floor are larger than the object")
        return self


class Material(Frozen):
    """Continuum parameters for deformables (the paper's Q4/Q5). SI units."""

    model: Literal["rope", "jelly", "metal", "sand", "foam", "plasticine"]
    youngs_modulus_pa: Annotated[float, Field(gt=0)] = 1e5
    poisson_ratio: Annotated[float, Field(ge=0.0, lt=0.5)] = 0.3
    density_kg_m3: Annotated[float, Field(gt=0)] = 1000.0
    friction_angle_deg: Annotated[float, Field(ge=0, lt=90)] | None = None
    yield_stress_pa: Annotated[float, Field(gt=0)] | None = None
    friction: Annotated[float, Field(ge=0, le=5)] = (
        0.5  # against the table (the pads bring their own; docs/contacts.md)
    )
    damping: Annotated[float, Field(ge=0)] = 0.0


class DeformableObject(Frozen):
    """A deformable body as particles (world frame, metres).

    ``solver``: "pd" (projective dynamics, for stiff 1D bodies like rope) or "mpm" (Material Point Method, for
    soft or granular matter). For ropes the particles are the ordered centreline; ``radius_m`` is the rope
    radius. For MPM bodies ``radius_m`` is half the particle spacing.
    """

    name: str = Field(pattern=r"^[A-Za-z0-9_\-]+$")
    solver: Literal["pd", "mpm"]
    particles_m: tuple[Vec3, ...]
    radius_m: Positive = 0.005
    material: Material
    total_mass_kg: Annotated[float, Field(gt=0)] | None = None  # overrides density * volume if given
    rgba: RGBA = (0.9, 0.5, 0.2, 1.0)

    @model_validator(mode="after")
    def _enough(self) -> DeformableObject:
        if len(self.particles_m) < 2:
            raise ValueError(f"deformable '{self.name}' needs at least 2 particles")
        return self

    @property
    def points(self) -> np.ndarray:
        return np.asarray(self.particles_m, dtype=float)


class GripperSpec(Frozen):
    """A floating parallel-jaw gripper with Franka-hand dimensions; the pose is the TCP between the fingertips."""

    start: Pose = Pose(position=(0.35, 0.0, 0.25), quat_wxyz=DOWNWARD_QUAT_WXYZ)
    start_width_m: Annotated[float, Field(ge=0, le=GRIPPER_MAX_WIDTH_M)] = GRIPPER_MAX_WIDTH_M
    finger_friction: Annotated[float, Field(gt=0, le=5)] = 1.2
    max_grip_force_n: Annotated[float, Field(gt=0)] = 70.0
    tool: Literal["fingers", "paddle"] = "fingers"  # "paddle": a flat plate between the fingers, for squeezing


class SceneSpec(Frozen):
    """A complete scene: table, rigid and deformable objects, the gripper, cameras and workspace limits."""

    table: Table = Table()
    objects: tuple[RigidObject, ...] = ()
    deformables: tuple[DeformableObject, ...] = ()
    gripper: GripperSpec = GripperSpec()
    cameras: tuple[CameraSpec, ...] = ()
    workspace: WorkspaceLimits = WorkspaceLimits()
    gravity_m_s2: Vec3 = (0.0, 0.0, -9.81)
    timestep_s: Annotated[float, Field(gt=0, le=0.01)] = 0.002
    base_dir: str | None = Field(default=None, exclude=True)  # where relative mesh paths resolve

    @model_validator(mode="after")
    def _unique_names(self) -> SceneSpec:
        names = [o.name for o in self.objects] + [d.name for d in self.deformables]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ValueError(f"object names must be unique; duplicated: {sorted(dup)}")
        return self

    @property
    def object_names(self) -> list[str]:
        return [o.name for o in self.objects] + [d.name for d in self.deformables]

    def object(self, name: str) -> RigidObject:
        for o in self.objects:
            if o.name == name:
                return o
        raise ConfigError(f"no rigid object named '{name}'; the scene has {[o.name for o in self.objects]}")

    def resolve(self, rel_path: str) -> Path:
        p = Path(rel_path)
        return p if p.is_absolute() or self.base_dir is None else Path(self.base_dir) / p

    # --- files -------------------------------------------------------------------------------------------
    @classmethod
    def load(cls, path: str | Path) -> SceneSpec:
        """Load ``scene.json`` (or a scene directory containing it)."""
        p = Path(path)
        if p.is_dir():
            p = p / "scene.json"
        if not p.exists():
            raise ConfigError(f"scene file {p} does not exist (pass a scene.json or a directory holding one)")
        try:
            data = json.loads(p.read_text())
        except json.JSONDecodeError as exc:
            raise ConfigError(f"{p} is not valid JSON: {exc}") from exc
        try:
            return cls.model_validate({**data, "base_dir": str(p.parent.resolve())})
        except ValueError as exc:
            raise ConfigError(f"{p} is not a valid scene: {exc}") from exc

    def save(self, path: str | Path) -> Path:
        p = Path(path)
        if p.suffix != ".json":
            p.mkdir(parents=True, exist_ok=True)
            p = p / "scene.json"
        p.write_text(self.model_dump_json(indent=1))
        return p
