"""Shared fixtures: tiny scenes built inline."""

from __future__ import annotations

import pytest

from simpact.core.scene import DOWNWARD_QUAT_WXYZ, GripperSpec, RigidObject, SceneSpec
from simpact.core.types import CameraIntrinsics, CameraSpec, Pose


@pytest.fixture
def carton_scene() -> SceneSpec:
    """A 7.5 x 7.5 x 20 cm carton (0.5 kg, mu 0.4) in front of a downward gripper."""
    return SceneSpec(
        objects=(
            RigidObject(
                name="carton",
                shape="box",
                size_m=(0.075, 0.075, 0.2),
                pose=Pose(position=(0.5, 0, 0.1)),
                mass_kg=0.5,
                friction=0.4,
            ),
        ),
        gripper=GripperSpec(start=Pose(position=(0.38, 0.0, 0.25), quat_wxyz=DOWNWARD_QUAT_WXYZ)),
        cameras=(CameraSpec.look_at((1.0, 0.4, 0.5), (0.5, 0.0, 0.05), CameraIntrinsics.from_fovy(50, 320, 240)),),
    )
