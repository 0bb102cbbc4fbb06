import json

import numpy as np
import pytest
from pydantic import ValidationError

from simpact.core.observation import Observation
from simpact.core.scene import DeformableObject, Material, RigidObject, SceneSpec
from simpact.core.types import CameraIntrinsics, CameraSpec, GripperState, Pose, Waypoint, WorkspaceLimits
from simpact.errors import ConfigError, ObservationError


def _round_trip(obj):
    return type(obj).model_validate_json(obj.model_dump_json())


def test_every_value_type_round_trips_through_json(carton_scene):
    """Pose, Waypoint, intrinsics, camera, workspace, gripper state and SceneSpec survive JSON unchanged."""
    pose = Pose.from_xyz_rpy((0.1, -0.2, 0.3), 0.1, 0.2, 0.3)
    items = [
        pose,
        Waypoint(pose=pose, gripper_width_m=0.04, duration_s=1.5),
        CameraIntrinsics(fx=600, fy=601, cx=320, cy=240, width=640, height=480),
        WorkspaceLimits(),
        GripperState(pose=pose, width_m=0.1),
        carton_scene.cameras[0],
        carton_scene,
        SceneSpec(
            deformables=(
                DeformableObject(
                    name="rope",
                    solver="pd",
                    particles_m=((0, 0, 0.01), (0.1, 0, 0.01)),
                    material=Material(model="rope"),
                ),
            )
        ),
    ]
    for it in items:
        assert _round_trip(it) == it


def test_pose_normalizes_quaternions_and_rejects_non_finite_values():
    """Quaternions are normalized to unit length (w >= 0); NaN positions fail validation."""
    np.testing.assert_allclose(Pose(quat_wxyz=(0, 0, 0, 2.0)).quat_wxyz, (0, 0, 0, 1.0))
    np.testing.assert_allclose(Pose(quat_wxyz=(-2.0, 0, 0, 0)).quat_wxyz, (1.0, 0, 0, 0))
    with pytest.raises(ValidationError):
        Pose(position=(float("nan"), 0, 0))


def test_waypoint_width_must_lie_between_closed_and_fully_open():
    """Gripper width follows the paper: 0.0 closed, 0.1 fully open; outside is rejected."""
    with pytest.raises(ValidationError):
        Waypoint(pose=Pose(), gripper_width_m=0.12, duration_s=1.0)


def test_non_rigid_camera_extrinsics_are_rejected_with_a_hint():
    """A scaled rotation in T_world_cam is not a rigid transform and the message says what to check."""
    K = CameraIntrinsics.from_fovy(50, 64, 48)
    T = np.eye(4)
    T[:3, :3] *= 2.0
    with pytest.raises(ValidationError, match="rigid"):
        CameraSpec.from_matrix(K, T)


def test_scene_rejects_duplicate_names_and_loads_with_a_clear_error(tmp_path):
    """Duplicate object names fail; a missing scene file names the problem."""
    o = RigidObject(name="a", shape="box", size_m=(0.1, 0.1, 0.1), pose=Pose())
    with pytest.raises(ValidationError, match="unique"):
        SceneSpec(objects=(o, o))
    with pytest.raises(ConfigError, match="does not exist"):
        SceneSpec.load(tmp_path / "nope.json")


def _obs(**over):
    K = CameraIntrinsics.from_fovy(50, 64, 48)
    base = dict(
        rgb=np.zeros((48, 64, 3), np.uint8),
        depth_m=np.full((48, 64), 0.8, np.float32),
        camera=CameraSpec.look_at((1, 0, 1), (0, 0, 0), K),
        instruction="push it",
        gripper=GripperState(pose=Pose(), width_m=0.1),
    )
    base.update(over)
    return Observation(**base)


def test_malformed_observations_get_errors_that_name_the_fix(tmp_path):
    """Missing depth, wrong shapes, millimetre depth and mismatched intrinsics each raise ObservationError."""
    with pytest.raises(ObservationError, match="depth is missing"):
        _obs(depth_m=None)
    with pytest.raises(ObservationError, match=r"\(H, W, 3\)"):
        _obs(rgb=np.zeros((48, 64), np.uint8))
    with pytest.raises(ObservationError, match="millimetres"):
        _obs(depth_m=np.full((48, 64), 800.0, np.float32))
    with pytest.raises(ObservationError, match="intrinsics"):
        _obs(rgb=np.zeros((24, 32, 3), np.uint8), depth_m=np.ones((24, 32), np.float32))
    with pytest.raises(ObservationError, match="lacks"):
        Observation.load(tmp_path)


def test_observation_directory_round_trips_and_zero_depth_becomes_missing(tmp_path):
    """save/load keeps rgb, depth (metres), camera and instruction; zero depth reads back as NaN."""
    d = np.full((48, 64), 0.8, np.float32)
    d[0, 0] = 0.0
    o = _obs(depth_m=d)
    o.save(tmp_path / "obs")
    o2 = Observation.load(tmp_path / "obs")
    assert np.isnan(o2.depth_m[0, 0])
    np.testing.assert_allclose(o2.depth_m[1:, 1:], 0.8)
    assert o2.camera == o.camera and o2.instruction == "push it"
    assert json.loads((tmp_path / "obs" / "robot.json").read_text())["gripper"]["width_m"] == 0.1
