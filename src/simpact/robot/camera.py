"""What a real world needs from a camera: one aligned RGB-D frame with its colour intrinsics, and the
calibrated camera pose that turns it into an observation."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from simpact.core.observation import Observation
from simpact.core.types import CameraIntrinsics, CameraSpec, GripperState, Pose, WorkspaceLimits


@dataclass(frozen=True, eq=False)
class Frame:
    """Colour (H, W, 3) uint8, depth (H, W) float32 metres aligned to the colour image (0 = missing), and the
    colour stream's intrinsics in simpact's convention (pixel u's centre at u + 0.5)."""

    rgb: np.ndarray
    depth_m: np.ndarray
    intrinsics: CameraIntrinsics
    meta: dict | None = None  # what the source knows: depth unit, frames averaged, serial number, ...

    def observation(
        self,
        T_world_cam: np.ndarray,
        instruction: str,
        gripper: GripperState,
        workspace: WorkspaceLimits,
        robot_base: Pose | None = None,
        name: str = "realsense",
    ) -> Observation:
        return Observation(
            rgb=self.rgb,
            depth_m=self.depth_m,
            camera=CameraSpec.from_matrix(self.intrinsics, np.asarray(T_world_cam, float), name),
            instruction=instruction,
            gripper=gripper,
            workspace=workspace,
            robot_base=robot_base,
        )


@runtime_checkable
class CameraSource(Protocol):
    """Anything that gives frames: a live RealSense, a recorded file, a test's canned frames."""

    def capture(self) -> Frame: ...

    def close(self) -> None: ...
