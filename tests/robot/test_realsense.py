"""RealSense capture without a camera: pyrealsense2's software device records synthetic colour and depth with
known intrinsics, and the capture from that recording reproduces them."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.ndimage import binary_erosion

pytest.importorskip(
    "pyrealsense2",
    reason="needs pyrealsense2 and libusb: pip install 'simpact[realsense]' and apt-get install libusb-1.0-0",
)

from simpact.cli.main import main  # noqa: E402
from simpact.core.observation import Observation  # noqa: E402
from simpact.core.types import CameraIntrinsics  # noqa: E402
from simpact.robot.realsense import CaptureConfig, RealSenseCamera, write_recording  # noqa: E402

H, W = 480, 640
K_COLOR = CameraIntrinsics(fx=605.25, fy=604.75, cx=321.25, cy=240.75, width=W, height=H)


def scene_depth() -> np.ndarray:
    """A tilted table at 0.7-0.9 m with a box at 0.55 m, in millimetres (the depth unit)."""
    d = (700 + 0.2 * np.arange(W)[None, :] + 0.1 * np.arange(H)[:, None]).astype(np.uint16)
    d[150:260, 300:420] = 550
    return d


@pytest.fixture
def frames():
    rng = np.random.default_rng(3)
    base = scene_depth()
    noise = (-2, -1, 1, 2)  # depth noise in depth units; the four frames average back to the scene
    depth = [base.astype(np.int32) + n for n in noise]
    for d in depth:
        d[40:44, 60:64] = 0  # a hole in every frame
    depth[0][10, 10] = 0  # valid in 3 of 4 frames: kept
    for d in depth[:3]:
        d[20, 20] = 0  # valid in 1 of 4 frames: dropped
    rgb = [rng.integers(0, 256, (H, W, 3), dtype=np.uint8) for _ in noise]
    return rgb, [d.astype(np.uint16) for d in depth], base


def test_a_recording_of_registered_streams_gives_back_the_intrinsics_colour_and_depth(tmp_path, frames):
    """Intrinsics exact; colour bit-exact (the last frame); the averaged depth equals the scene within the depth
    unit; a pixel valid in 3 of 4 frames is kept, one valid in 1 of 4 is missing, a hole stays a hole when
    hole filling is off."""
    rgb, depth, base = frames
    rec = write_recording(tmp_path / "synthetic.db3", rgb, depth, K_COLOR)
    with RealSenseCamera(CaptureConfig(source=str(rec), frames=4, hole_filling="off")) as cam:
        f = cam.capture()
    assert f.intrinsics == K_COLOR
    assert f.meta["registered"] and f.meta["frames_averaged"] == 4 and f.meta["depth_unit_m"] == 0.001
    np.testing.assert_array_equal(f.rgb, rgb[-1])
    valid = np.ones((H, W), bool)
    valid[40:44, 60:64] = False
    valid[20, 20] = False
    assert np.array_equal(f.depth_m > 0, valid)
    expected = base.astype(np.float64) * 0.001
    expected[10, 10] = (base[10, 10] + (-1 + 1 + 2) / 3) * 0.001  # the mean of the three frames that saw it
    np.testing.assert_allclose(f.depth_m[valid], expected[valid], atol=0.001)
    np.testing.assert_allclose(f.depth_m[valid], expected[valid], atol=1e-6)  # in fact to float32 precision


def test_the_cameras_hole_filling_fills_a_hole_with_its_farther_neighbour(tmp_path, frames):
    """With hole_filling="farthest" the 4 x 4 hole gets depth from its neighbourhood, never nearer than it."""
    rgb, depth, base = frames
    rec = write_recording(tmp_path / "synthetic.db3", rgb, depth, K_COLOR)
    with RealSenseCamera(CaptureConfig(source=str(rec), frames=4, hole_filling="farthest")) as cam:
        f = cam.capture()
    hole = f.depth_m[40:44, 60:64]
    around = base[38:46, 58:66].astype(float) * 0.001
    assert np.all(hole > 0) and hole.min() >= around.min() - 1e-6 and hole.max() <= around.max() + 1e-6


def test_depth_from_another_viewpoint_is_aligned_to_the_colour_camera(tmp_path):
    """Depth camera with other intrinsics, 15 mm beside the colour camera: the aligned depth of a plane at 0.8 m
    and a box face at 0.6 m lands on the colour pixels the pinhole model predicts, within the depth unit."""
    K_depth = CameraIntrinsics(fx=420.0, fy=420.0, cx=321.0, cy=239.0, width=W, height=H)
    t = np.array([-0.015, 0.0, 0.0])  # depth-camera points to the colour camera: p_c = p_d + t
    T = np.eye(4)
    T[:3, 3] = t
    d = np.full((H, W), 800, np.uint16)
    d[150:300, 250:420] = 600
    rec = write_recording(
        tmp_path / "stereo.db3", [np.zeros((H, W, 3), np.uint8)] * 2, [d] * 2, K_COLOR, K_depth, T_color_depth=T
    )
    with RealSenseCamera(CaptureConfig(source=str(rec), frames=2, hole_filling="off")) as cam:
        f = cam.capture()
    assert not f.meta["registered"] and f.intrinsics == K_COLOR
    u, v = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)

    def seen(Z):  # which depth pixel a colour pixel sees if the surface there is at depth Z
        ud = np.floor(K_depth.fx * ((u - K_COLOR.cx) / K_COLOR.fx * Z - t[0]) / Z + K_depth.cx)
        vd = np.floor(K_depth.fy * ((v - K_COLOR.cy) / K_COLOR.fy * Z - t[1]) / Z + K_depth.cy)
        inside = (ud >= 0) & (ud < W) & (vd >= 0) & (vd < H)
        return inside, inside & (ud >= 250) & (ud < 420) & (vd >= 150) & (vd < 300)

    in6, box6 = seen(0.6)
    in8, box8 = seen(0.8)
    box = binary_erosion(box6 & box8, iterations=2)
    plane = binary_erosion(in6 & in8 & ~box6 & ~box8, iterations=2)
    assert box.sum() > 40000 and plane.sum() > 200000
    np.testing.assert_allclose(f.depth_m[box], 0.6, atol=0.001)
    np.testing.assert_allclose(f.depth_m[plane], 0.8, atol=0.001)


def test_simpact_capture_writes_an_observation_that_loads_back(tmp_path, frames):
    """`simpact capture --bag ... --calibration ... --robot-state ... --json` writes a complete observation
    directory with the recording's intrinsics, the calibrated T_world_cam and the robot's state."""
    rgb, depth, base = frames
    rec = write_recording(tmp_path / "synthetic.db3", rgb, depth, K_COLOR)
    T = np.array([[0, -1, 0, 0.5], [-0.8, 0, -0.6, 0.9], [0.6, 0, -0.8, 1.0], [0, 0, 0, 1.0]])
    (tmp_path / "cal.json").write_text(json.dumps({"T_world_cam": T.tolist(), "reprojection_error_px": 0.2}))
    robot = {
        "gripper": {"pose": {"position": [0.4, 0.0, 0.3], "quat_wxyz": [0, 1, 0, 0]}, "width_m": 0.08},
        "workspace": {"x": [0.25, 0.75], "y": [-0.35, 0.35], "z": [0.01, 0.5]},
    }
    (tmp_path / "robot.json").write_text(json.dumps(robot))
    out = tmp_path / "obs"
    res = CliRunner().invoke(
        main,
        [
            "capture",
            "--out",
            str(out),
            "--bag",
            str(rec),
            "--frames",
            "4",
            "--hole-filling",
            "off",
            "--calibration",
            str(tmp_path / "cal.json"),
            "--instruction",
            "push the box forward",
            "--robot-state",
            str(tmp_path / "robot.json"),
            "--json",
        ],
        catch_exceptions=False,
    )
    assert res.exit_code == 0, res.output
    summary = json.loads(res.output)
    assert summary["complete"] and summary["frame"] == "world" and summary["frames_averaged"] == 4
    obs = Observation.load(out)
    assert obs.camera.intrinsics == K_COLOR and obs.instruction == "push the box forward"
    np.testing.assert_allclose(obs.camera.T, T, atol=1e-12)
    np.testing.assert_array_equal(obs.rgb, rgb[-1])
    assert obs.gripper.width_m == 0.08
    ok = np.isfinite(obs.depth_m)
    np.testing.assert_allclose(obs.depth_m[ok], base[ok] * 0.001, atol=0.001)


def test_a_capture_without_calibration_holds_images_and_intrinsics_only(tmp_path, frames):
    """No calibration, instruction or robot: rgb, depth and the intrinsics in the camera frame, and it says so;
    with a robot state (eye-to-hand calibration images) robot.json is written too."""
    rgb, depth, _ = frames
    rec = write_recording(tmp_path / "synthetic.db3", rgb, depth, K_COLOR)
    res = CliRunner().invoke(
        main, ["capture", "--out", str(tmp_path / "cap"), "--bag", str(rec), "--json"], catch_exceptions=False
    )
    summary = json.loads(res.output)
    assert res.exit_code == 0 and not summary["complete"] and summary["frame"] == "camera"
    assert set(summary["missing"]) == {"calibration", "instruction", "robot state"}
    cam = json.loads((tmp_path / "cap" / "camera.json").read_text())
    assert cam["intrinsics"]["cx"] == 321.25 and np.allclose(cam["T_world_cam"], np.eye(4))
    assert not (tmp_path / "cap" / "robot.json").exists()
    robot = {"gripper": {"pose": {"position": [0.4, 0.0, 0.3], "quat_wxyz": [0, 1, 0, 0]}, "width_m": 0.08}}
    (tmp_path / "robot.json").write_text(json.dumps(robot))
    res = CliRunner().invoke(
        main,
        [
            "capture",
            "--out",
            str(tmp_path / "cap2"),
            "--bag",
            str(rec),
            "--robot-state",
            str(tmp_path / "robot.json"),
            "--json",
        ],
        catch_exceptions=False,
    )
    assert json.loads(res.output)["missing"] == ["calibration", "instruction"]
    assert json.loads((tmp_path / "cap2" / "robot.json").read_text()) == robot


def test_a_recording_must_be_a_ros2_bag():
    """librealsense 2.59 records .db3 files; another suffix is refused with the reason."""
    with pytest.raises(Exception, match="db3"):
        write_recording("x.bag", [], [], K_COLOR)
