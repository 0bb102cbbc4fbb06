"""ChArUco calibration on rendered images: a board texture at a known pose in a lab scene (the lab's table,
lights and tripod camera with D435 intrinsics), rendered by MuJoCo; the recovered camera pose must match the
lab camera's within 2 mm and 0.2 degrees."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner
from PIL import Image

pytest.importorskip("cv2", reason="needs OpenCV's aruco module: pip install 'simpact[calibration]'")

from simpact.cli.main import main  # noqa: E402
from simpact.core import geometry as geo  # noqa: E402
from simpact.core.scene import SceneSpec  # noqa: E402
from simpact.core.types import CameraSpec  # noqa: E402
from simpact.lab.camera import tripod_camera  # noqa: E402
from simpact.robot.calibration import (  # noqa: E402
    CalibrationError,
    CharucoBoard,
    board_pose_on_table,
    calibrate_board_in_gripper,
    calibrate_board_on_table,
    load_calibration,
)
from simpact.sim.mujoco.builder import build_spec  # noqa: E402
from simpact.sim.mujoco.gl import mujoco  # noqa: E402
from simpact.sim.mujoco.render import OffscreenRenderer  # noqa: E402

BOARD = CharucoBoard(squares_x=7, squares_y=5, square_m=0.05, marker_m=0.037, dictionary="DICT_4X4_100")


def pose_error(T, T_true) -> tuple[float, float]:
    """(position error in mm, rotation error in degrees)."""
    dR = T[:3, :3].T @ T_true[:3, :3]
    ang = np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1)))
    return float(np.linalg.norm(T[:3, 3] - T_true[:3, 3]) * 1000), float(ang)


def render_board(camera: CameraSpec, board_poses: list[np.ndarray]) -> list[np.ndarray]:
    """The lab scene (table, lights, the camera) with a 1 mm board whose top face carries the ChArUco texture,
    texture (s, t) = board (x, y) / size, rendered with 8x multisampling at each of the board poses (board frame:
    OpenCV's, z into the board)."""
    spec = build_spec(SceneSpec(objects=(), cameras=(camera,)), include_gripper=False)
    img = BOARD.image(200)
    tex = spec.add_texture(
        name="charuco", type=mujoco.mjtTexture.mjTEXTURE_2D, width=img.shape[1], height=img.shape[0], nchannel=3
    )
    tex.data = np.repeat(img[..., None], 3, axis=2).tobytes()
    mat = spec.add_material(name="charuco")
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "charuco"
    w, h = BOARD.size_m
    t = 0.001
    verts = [[0, 0, 0], [w, 0, 0], [w, h, 0], [0, h, 0], [0, 0, t], [w, 0, t], [w, h, t], [0, h, t]]
    st = [[0, 0], [1, 0], [1, 1], [0, 1]] * 2
    faces = [
        [0, 2, 1],
        [0, 3, 2],
        [4, 5, 6],
        [4, 6, 7],
        [0, 1, 5],
        [0, 5, 4],
        [1, 2, 6],
        [1, 6, 5],
        [2, 3, 7],
        [2, 7, 6],
        [3, 0, 4],
        [3, 4, 7],
    ]
    spec.add_mesh(
        name="board",
        uservert=np.ravel(verts).tolist(),
        userface=np.ravel(faces).tolist(),
        usertexcoord=np.ravel(st).tolist(),
    )
    body = spec.worldbody.add_body(name="board", mocap=True)
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname="board", material="charuco", contype=0, conaffinity=0)
    model = spec.compile()
    model.vis.quality.offsamples = 8
    data = mujoco.MjData(model)
    out = []
    with OffscreenRenderer(model, camera.intrinsics.width, camera.intrinsics.height, fast=False) as r:
        for T in board_poses:
            data.mocap_pos[0], data.mocap_quat[0] = T[:3, 3], geo.matrix_to_quat(T[:3, :3])
            mujoco.mj_forward(model, data)
            out.append(r.rgb(data, camera.name))
    return out


@pytest.fixture(scope="module")
def camera() -> CameraSpec:
    return tripod_camera(np.random.default_rng(7))


def test_one_image_of_a_board_on_the_table_recovers_the_lab_camera(camera):
    """A board lying on the table at a known pose, one rendered image: within 2 mm and 0.2 deg."""
    T_wb = board_pose_on_table((0.36, 0.13, 0.001), yaw_deg=8.0)
    cal = calibrate_board_on_table(render_board(camera, [T_wb]), camera.intrinsics, BOARD, T_wb)
    mm, deg = pose_error(cal.T_world_cam, camera.T)
    assert mm < 2.0 and deg < 0.2, (mm, deg)
    assert cal.corners >= 20 and cal.reprojection_error_px < 0.5 and not cal.warnings


def test_three_board_poses_recover_the_lab_camera_more_tightly(camera):
    """The board moved to three measured poses: one PnP over every corner, within 1 mm and 0.1 deg."""
    poses = [
        board_pose_on_table((0.36, 0.13, 0.001), 8.0),
        board_pose_on_table((0.42, -0.12, 0.001), -20.0),
        board_pose_on_table((0.55, 0.05, 0.001), 95.0),
    ]
    cal = calibrate_board_on_table(render_board(camera, poses), camera.intrinsics, BOARD, poses)
    mm, deg = pose_error(cal.T_world_cam, camera.T)
    assert cal.images == 3 and mm < 1.0 and deg < 0.1, (mm, deg)


def test_a_board_held_by_the_gripper_recovers_the_camera_and_the_mount(camera):
    """Eye-to-hand: five gripper poses turning about different axes with an unknown mount; the camera within
    1 mm and 0.1 deg, the mount within 1 mm (the hand-eye solve alone is 1.9 mm off; the joint refinement on
    the corners brings it to 0.2 mm)."""
    T_tcp_board = geo.make_transform(geo.rpy_to_matrix(np.pi, 0.0, 0.3), np.array([-0.12, -0.08, 0.03]))
    tcps = [
        geo.make_transform(geo.rpy_to_matrix(r, p, y), np.array(x))
        for (x, (r, p, y)) in [
            ((0.45, 0.0, 0.25), (0.0, 0.0, 0.0)),
            ((0.5, 0.1, 0.22), (0.35, 0.0, 0.2)),
            ((0.42, -0.1, 0.28), (0.0, 0.4, -0.3)),
            ((0.55, 0.05, 0.3), (-0.3, 0.25, 0.5)),
            ((0.48, -0.05, 0.2), (0.2, -0.35, -0.6)),
        ]
    ]
    images = render_board(camera, [T @ T_tcp_board for T in tcps])
    cal = calibrate_board_in_gripper(images, camera.intrinsics, BOARD, tcps)
    mm, deg = pose_error(cal.T_world_cam, camera.T)
    assert mm < 1.0 and deg < 0.1, (mm, deg)
    assert np.linalg.norm(cal.T_tcp_board[:3, 3] - T_tcp_board[:3, 3]) < 0.001


def test_a_wrong_square_size_shows_up_as_a_scale_error_and_an_image_without_a_board_is_refused(camera):
    """Calibrating with the wrong square size misplaces the camera by centimetres; no board at all is an error
    naming the board's parameters."""
    T_wb = board_pose_on_table((0.36, 0.13, 0.001), yaw_deg=8.0)
    img = render_board(camera, [T_wb])
    wrong = BOARD.model_copy(update={"square_m": 0.045, "marker_m": 0.0333})
    mm, _ = pose_error(calibrate_board_on_table(img, camera.intrinsics, wrong, T_wb).T_world_cam, camera.T)
    assert mm > 20
    with pytest.raises(CalibrationError, match="7 x 5 squares"):
        calibrate_board_on_table([np.full_like(img[0], 128)], camera.intrinsics, BOARD, T_wb)


def test_simpact_calibrate_writes_t_world_cam_from_a_capture_directory(camera, tmp_path):
    """`simpact calibrate DIR --board-pose ... --json` reads a capture's rgb.png and intrinsics and writes a
    calibration file that `simpact capture --calibration` and the Franka world read back."""
    T_wb = board_pose_on_table((0.36, 0.13, 0.001), yaw_deg=8.0)
    cap = tmp_path / "cap"
    cap.mkdir()
    Image.fromarray(render_board(camera, [T_wb])[0]).save(cap / "rgb.png")
    (cap / "camera.json").write_text(CameraSpec.from_matrix(camera.intrinsics, np.eye(4)).model_dump_json())
    out = tmp_path / "calibration.json"
    res = CliRunner().invoke(
        main,
        [
            "calibrate",
            str(cap),
            "--board",
            "7x5",
            "--square",
            "0.05",
            "--marker",
            "0.037",
            "--board-pose",
            "0.36,0.13,0.001,8",
            "--out",
            str(out),
            "--json",
        ],
        catch_exceptions=False,
    )
    assert res.exit_code == 0, res.output
    summary = json.loads(res.output)
    assert summary["ok"] and summary["reprojection_error_px"] < 0.5 and summary["warnings"] == []
    mm, deg = pose_error(load_calibration(out).T_world_cam, camera.T)
    assert mm < 2.0 and deg < 0.2


def test_the_printable_board_has_ten_pixels_per_millimetre(tmp_path):
    """`simpact calibrate --write-board` (docs/real_robot.md) writes the board edge to edge at 254 dpi."""
    out = tmp_path / "board.png"
    res = CliRunner().invoke(
        main,
        ["calibrate", "--write-board", str(out), "--board", "7x5", "--square", "0.04", "--marker", "0.03", "--json"],
        catch_exceptions=False,
    )
    assert res.exit_code == 0 and json.loads(res.output)["ok"]
    assert Image.open(out).size == (2800, 2000)
