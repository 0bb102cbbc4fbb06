"""Frozen, validated value types that cross every API boundary. All round-trip through JSON.

Units: metres, seconds, radians, kilograms. Quaternions are (w, x, y, z). The world frame has z up
and the table top at z = 0.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

import numpy as np
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, field_validator, model_validator

from simpact.core import geometry as geo

GRIPPER_MAX_WIDTH_M = 0.1  # the paper's convention: 0.0 closed, 0.1 fully open


def _finite(v: float) -> float:
    if not math.isfinite(v):
        raise ValueError(f"must be finite, got {v}")
    return v


Finite = Annotated[float, AfterValidator(_finite)]
Vec3 = tuple[Finite, Finite, Finite]
Quat = tuple[Finite, Finite, Finite, Finite]


class Frozen(BaseModel):
    """Base for value types: immutable, no unknown fields, validated once at construction."""

    model_config = ConfigDict(frozen=True, extra="forbid")


class Pose(Frozen):
    """A rigid pose in the world frame: position in metres, orientation as a (w, x, y, z) quaternion."""

    position: Vec3 = (0.0, 0.0, 0.0)
    quat_wxyz: Quat = (1.0, 0.0, 0.0, 0.0)

    @field_validator("quat_wxyz")
    @classmethod
    def _unit(cls, q: Quat) -> Quat:
        return tuple(float(x) for x in geo.quat_normalize(np.array(q)))  # type: ignore[return-value]

    @classmethod
    def from_matrix(cls, T_world_body: np.ndarray) -> Pose:
        T = np.asarray(T_world_body, float)
        return cls(position=tuple(T[:3, 3]), quat_wxyz=tuple(geo.matrix_to_quat(T[:3, :3])))

    @classmethod
    def from_xyz_rpy(cls, xyz, roll: float = 0.0, pitch: float = 0.0, yaw: float = 0.0) -> Pose:
        return cls(position=tuple(float(v) for v in xyz), quat_wxyz=tuple(geo.rpy_to_quat(roll, pitch, yaw)))

    @property
    def p(self) -> np.ndarray:
        return np.array(self.position)

    @property
    def q(self) -> np.ndarray:
        return np.array(self.quat_wxyz)

    def as_matrix(self) -> np.ndarray:
        return geo.make_transform(geo.quat_to_matrix(self.q), self.p)

    def rpy(self) -> tuple[float, float, float]:
        return geo.quat_to_rpy(self.q)

    def compose(self, other: Pose) -> Pose:
        """self * other (other expressed in self's frame)."""
        return Pose.from_matrix(self.as_matrix() @ other.as_matrix())

    def inverse(self) -> Pose:
        return Pose.from_matrix(geo.invert_transform(self.as_matrix()))


class Waypoint(Frozen):
    """One end-effector target: TCP pose in the world frame, gripper width and time to reach it."""

    pose: Pose
    gripper_width_m: Annotated[float, Field(ge=0.0, le=GRIPPER_MAX_WIDTH_M)]
    duration_s: Annotated[float, Field(gt=0.0, le=60.0)]

    def to_context(self) -> dict:
        """The paper's rollout-context form: position, orientation (w, x, y, z), gripper_width, duration."""
        return {
            "position": [round(v, 4) for v in self.pose.position],
            "orientation": [round(v, 4) for v in self.pose.quat_wxyz],
            "gripper_width": round(self.gripper_width_m, 4),
            "duration": round(self.duration_s, 3),
        }

    @classmethod
    def from_context(cls, d: dict) -> Waypoint:
        return cls(
            pose=Pose(position=tuple(d["position"]), quat_wxyz=tuple(d["orientation"])),
            gripper_width_m=d["gripper_width"],
            duration_s=d["duration"],
        )


class GripperState(Frozen):
    """Proprioception: the TCP pose (between the fingertips), the opening width in metres and the mounted tool
    ("fingers", or "paddle": flat plates for squeezing); the robot knows its end effector, the camera need not."""

    pose: Pose
    width_m: Annotated[float, Field(ge=0.0, le=GRIPPER_MAX_WIDTH_M + 1e-3)]
    tool: Literal["fingers", "paddle"] = "fingers"


class WorkspaceLimits(Frozen):
    """The box the gripper's TCP must stay inside (metres): ``x``, ``y``, ``z`` ranges along the axes of ``frame``,
    the box's own frame given in the frame of the observation (None: that frame's own axes, the usual case). A
    world seen in a frame turned against its robot's (``simpact.worlds.moved``) keeps its box exactly this way,
    never shrunk to an axis-aligned one inside it."""

    x: tuple[Finite, Finite] = (0.2, 0.8)
    y: tuple[Finite, Finite] = (-0.4, 0.4)
    z: tuple[Finite, Finite] = (0.005, 0.5)
    frame: Pose | None = None

    @model_validator(mode="after")
    def _ordered(self) -> WorkspaceLimits:
        for axis in ("x", "y", "z"):
            lo, hi = getattr(self, axis)
            if not lo < hi:
                raise ValueError(f"workspace limit {axis}=({lo}, {hi}) must have min < max")
        return self

    def in_box_frame(self, position_m) -> np.ndarray:
        """A point (in the observation's frame) in the box's own frame, where the ranges apply."""
        p = np.asarray(position_m, float)
        if self.frame is None:
            return p
        return self.frame.as_matrix()[:3, :3].T @ (p - np.asarray(self.frame.position, float))

    def violation(self, position_m) -> str | None:
        """None if inside, else a sentence naming the axis, the value and the limit."""
        p = self.in_box_frame(position_m)
        where = "" if self.frame is None else " (along the workspace box's own axes)"
        for i, axis in enumerate("xyz"):
            lo, hi = getattr(self, axis)
            v = float(p[i])
            if v < lo - 1e-9:
                return f"{axis}={v:.3f} m is below the workspace minimum {axis}_min={lo:.3f} m{where}"
            if v > hi + 1e-9:
                return f"{axis}={v:.3f} m is above the workspace maximum {axis}_max={hi:.3f} m{where}"
        return None

    def as_context(self) -> dict:
        out: dict = {"x": list(self.x), "y": list(self.y), "z": list(self.z)}
        if self.frame is not None:
            out["frame"] = {"position": list(self.frame.position), "orientation": list(self.frame.quat_wxyz)}
        return out


class CameraIntrinsics(Frozen):
    """Pinhole intrinsics in pixels for an image of ``width`` x ``height``; OpenCV convention."""

    fx: Annotated[float, Field(gt=0)]
    fy: Annotated[float, Field(gt=0)]
    cx: Finite
    cy: Finite
    width: Annotated[int, Field(gt=0)]
    height: Annotated[int, Field(gt=0)]

    @model_validator(mode="after")
    def _principal_point_inside(self) -> CameraIntrinsics:
        if not (0 <= self.cx <= self.width and 0 <= self.cy <= self.height):
            raise ValueError(
                f"principal point ({self.cx}, {self.cy}) lies outside the {self.width}x{self.height} image: "
                "check that cx, cy are in pixels and that width/height match the image"
            )
        return self

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    @property
    def fovy_deg(self) -> float:
        return float(np.degrees(2 * np.arctan(self.height / (2 * self.fy))))

    @classmethod
    def from_fovy(cls, fovy_deg: float, width: int, height: int) -> CameraIntrinsics:
        f = height / (2 * np.tan(np.radians(fovy_deg) / 2))
        return cls(fx=f, fy=f, cx=width / 2, cy=height / 2, width=width, height=height)

    def backproject(self, depth_m: np.ndarray) -> np.ndarray:
        """Depth image (H, W) in metres to camera-frame points (H, W, 3); missing depth gives NaN."""
        H, W = depth_m.shape
        u, v = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
        z = np.where(depth_m > 0, depth_m, np.nan)
        x = (u - self.cx) / self.fx * z
        y = (v - self.cy) / self.fy * z
        return np.stack([x, y, z], axis=-1)

    def project(self, points_cam: np.ndarray) -> np.ndarray:
        """Camera-frame points (N, 3) to pixel coordinates (N, 2) (u right, v down)."""
        P = np.asarray(points_cam, float)
        return np.stack([self.fx * P[:, 0] / P[:, 2] + self.cx, self.fy * P[:, 1] / P[:, 2] + self.cy], -1)


class CameraSpec(Frozen):
    """A calibrated camera: intrinsics plus ``T_world_cam`` (OpenCV camera axes: x right, y down, z forward)."""

    name: str = "main"
    intrinsics: CameraIntrinsics
    T_world_cam: tuple[tuple[Finite, Finite, Finite, Finite], ...]

    @field_validator("T_world_cam")
    @classmethod
    def _rigid(cls, T):
        M = np.array(T, dtype=float)
        if M.shape != (4, 4):
            raise ValueError(f"T_world_cam must be 4x4, got shape {M.shape}")
        if not geo.is_rigid_transform(M, atol=1e-3):
            raise ValueError(
                "T_world_cam is not a rigid transform (rotation must be orthonormal with det +1 and last row "
                "0 0 0 1); check that it is camera-to-world in metres, not a projection matrix"
            )
        return T

    @property
    def T(self) -> np.ndarray:
        return np.array(self.T_world_cam, dtype=float)

    @classmethod
    def from_matrix(cls, intrinsics: CameraIntrinsics, T_world_cam: np.ndarray, name: str = "main") -> CameraSpec:
        return cls(name=name, intrinsics=intrinsics, T_world_cam=tuple(tuple(float(v) for v in r) for r in T_world_cam))

    @classmethod
    def look_at(cls, eye, target, intrinsics: CameraIntrinsics, name: str = "main") -> CameraSpec:
        return cls.from_matrix(intrinsics, geo.look_at(np.asarray(eye), np.asarray(target)), name)
