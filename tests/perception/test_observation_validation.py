"""Malformed observations fail with an ObservationError that names the fix."""

import json

import numpy as np
import pytest

from simpact.core.observation import Observation, camera_from_arrays
from simpact.core.types import CameraIntrinsics, CameraSpec, GripperState, Pose
from simpact.errors import ObservationError

K = CameraIntrinsics.from_fovy(55.0, 64, 48)
CAM = CameraSpec.look_at((0.0, 0.0, 0.6), (0.5, 0.0, 0.0), K)
GRIP = GripperState(pose=Pose(position=(0.3, 0.0, 0.3)), width_m=0.05)


def make(depth=None, rgb=None, camera=CAM):
    depth = np.full((48, 64), 0.7, np.float32) if depth is None else depth
    rgb = np.zeros((48, 64, 3), np.uint8) if rgb is None else rgb
    return Observation(rgb=rgb, depth_m=depth, camera=camera, instruction="push the box", gripper=GRIP)


def test_millimetre_depth_passed_as_metres_is_rejected():
    """A depth image in millimetres is refused with a message saying to divide by 1000."""
    with pytest.raises(ObservationError, match="millimetres"):
        make(depth=np.full((48, 64), 700.0, np.float32))


def test_nan_and_zero_depth_become_missing():
    """Zero and NaN depth pixels are both stored as NaN (missing)."""
    d = np.full((48, 64), 0.7, np.float32)
    d[0, 0], d[1, 1], d[2, 2] = 0.0, np.nan, -1.0
    obs = make(depth=d)
    assert np.isnan(obs.depth_m[[0, 1, 2], [0, 1, 2]]).all()
    assert np.isfinite(obs.depth_m).sum() == 48 * 64 - 3


def test_large_sentinel_depth_is_rejected():
    """A few huge 'missing' sentinels (65535) are refused with a message to use 0 or NaN."""
    d = np.full((48, 64), 0.7, np.float32)
    d[:2] = 65535.0
    with pytest.raises(ObservationError, match="0 or NaN"):
        make(depth=d)


def test_image_size_must_match_intrinsics():
    """An image whose size differs from the intrinsics is refused with a message to rescale fx, fy, cx, cy."""
    with pytest.raises(ObservationError, match="scale fx"):
        make(depth=np.full((40, 64), 0.7, np.float32), rgb=np.zeros((40, 64, 3), np.uint8))


def test_depth_and_rgb_shapes_must_agree():
    """Depth not aligned to the colour image is refused."""
    with pytest.raises(ObservationError, match="align depth"):
        make(depth=np.full((48, 60), 0.7, np.float32))


def test_all_missing_depth_is_rejected():
    """A depth image with no valid pixel is refused."""
    with pytest.raises(ObservationError, match="no valid pixel"):
        make(depth=np.zeros((48, 64), np.float32))


@pytest.mark.parametrize("bad", [np.diag([1.0, 1.0, -1.0, 1.0]), np.diag([2.0, 2.0, 2.0, 1.0]), np.ones((3, 4))])
def test_non_rigid_extrinsics_from_arrays_are_rejected(bad):
    """A mirrored, scaled or non-4x4 T_world_cam passed as arrays raises ObservationError naming the fix."""
    with pytest.raises(ObservationError, match="T_world_cam"):
        camera_from_arrays(K.K, bad, 64, 48)


def test_non_rigid_extrinsics_in_camera_json_are_rejected(tmp_path):
    """A camera.json with a scaled T_world_cam raises ObservationError, not a pydantic error."""
    make().save(tmp_path)
    cam = json.loads((tmp_path / "camera.json").read_text())
    cam["T_world_cam"] = (np.diag([1000.0, 1000.0, 1000.0, 1.0])).tolist()
    (tmp_path / "camera.json").write_text(json.dumps(cam))
    with pytest.raises(ObservationError, match="not rigid"):
        Observation.load(tmp_path)


def test_missing_files_are_named(tmp_path):
    """A directory lacking depth lists the accepted depth files."""
    make().save(tmp_path)
    (tmp_path / "depth.npy").unlink()
    with pytest.raises(ObservationError, match="depth.png"):
        Observation.load(tmp_path)


def test_directory_round_trip_keeps_missing_depth(tmp_path):
    """Saving and loading keeps the depth values and the missing pixels."""
    d = np.full((48, 64), 0.7, np.float32)
    d[3, 4] = np.nan
    back = Observation.load(make(depth=d).save(tmp_path))
    np.testing.assert_allclose(np.nan_to_num(back.depth_m), np.nan_to_num(d), atol=1e-7)
    assert np.isnan(back.depth_m[3, 4])
