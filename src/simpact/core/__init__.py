"""Core value types and geometry shared by every part of simpact."""

from simpact.core.types import (
    CameraIntrinsics,
    CameraSpec,
    GripperState,
    Pose,
    Waypoint,
    WorkspaceLimits,
)

__all__ = ["CameraIntrinsics", "CameraSpec", "GripperState", "Pose", "Waypoint", "WorkspaceLimits"]
