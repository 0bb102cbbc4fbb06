"""``simpact calibrate IMAGES... --out calibration.json``: the camera's pose in the robot's frame from a ChArUco
board on the table (``--board-pose``) or held by the gripper (``--gripper``); ``--write-board`` prints one."""

from __future__ import annotations

import json
from pathlib import Path

import click

from simpact.cli._common import emit, handle_errors, json_option


@click.command("calibrate")
@click.argument("images", nargs=-1, type=click.Path(exists=True))
@click.option(
    "--out",
    "out_path",
    default="calibration.json",
    show_default=True,
    type=click.Path(dir_okay=False),
    help="The calibration file to write (T_world_cam, camera-to-world, OpenCV axes).",
)
@click.option("--board", "board_dims", default="7x5", show_default=True, help="Squares across x down.")
@click.option("--square", "square_m", default=0.04, show_default=True, help="Square side in metres, as printed.")
@click.option("--marker", "marker_m", default=0.03, show_default=True, help="Marker side in metres, as printed.")
@click.option("--dictionary", default="DICT_4X4_100", show_default=True, help="The ArUco dictionary.")
@click.option(
    "--board-pose",
    default=None,
    help="Board on the table: its origin corner x,y,z (m, world frame) and the yaw of its x edge (deg); "
    "no default: give it or --gripper.",
)
@click.option(
    "--gripper",
    "in_gripper",
    is_flag=True,
    help="Board held by the gripper: each image directory's robot.json gives the TCP pose.",
)
@click.option(
    "--intrinsics",
    default=None,
    type=click.Path(exists=True, dir_okay=False),
    help="A camera.json with the intrinsics (default: the one in each image's directory).",
)
@click.option("--warn-px", default=1.0, show_default=True, help="Warn above this RMS reprojection error (px).")
@click.option(
    "--write-board",
    default=None,
    type=click.Path(dir_okay=False),
    help="Write the board as a PNG to print at 100 % (10 px per mm) and exit (default: calibrate).",
)
@json_option
@handle_errors
def calibrate(
    images,
    out_path,
    board_dims,
    square_m,
    marker_m,
    dictionary,
    board_pose,
    in_gripper,
    intrinsics,
    warn_px,
    write_board,
    as_json,
):
    """Find the board in IMAGES (PNG files or directories `simpact capture` wrote) and solve T_world_cam."""
    import numpy as np
    from PIL import Image

    from simpact.core.types import CameraSpec, GripperState
    from simpact.errors import ConfigError
    from simpact.robot import calibration as cal

    try:
        sx, sy = (int(v) for v in board_dims.lower().split("x"))
    except ValueError as exc:
        raise ConfigError(f"--board is squares across x down, e.g. 7x5, got {board_dims!r}") from exc
    board = cal.CharucoBoard(squares_x=sx, squares_y=sy, square_m=square_m, marker_m=marker_m, dictionary=dictionary)
    if write_board:
        img = board.image(px_per_square=int(round(square_m * 10000)))
        Image.fromarray(img).save(write_board, dpi=(254, 254))
        emit(
            {"ok": True, "board": str(write_board), "size_m": board.size_m},
            as_json,
            f"wrote {write_board}: print at 100 % ({board.size_m[0] * 100:.0f} x {board.size_m[1] * 100:.0f} cm), "
            "check a square with a ruler",
        )
        return
    if not images:
        raise ConfigError("name the images: PNG files or capture directories (simpact capture --out DIR)")
    if (board_pose is None) == (not in_gripper):
        raise ConfigError("say where the board is: --board-pose x,y,z,yaw_deg (on the table) or --gripper (held)")
    rgbs, Ks, tcps = [], [], []
    for item in images:
        p = Path(item)
        rgb_path, cam_path = (p / "rgb.png", p / "camera.json") if p.is_dir() else (p, None)
        rgbs.append(np.asarray(Image.open(rgb_path).convert("RGB")))
        cam_file = Path(intrinsics) if intrinsics else cam_path
        if cam_file is None or not cam_file.exists():
            raise ConfigError(f"no intrinsics for {item}: pass --intrinsics camera.json or a capture directory")
        Ks.append(CameraSpec.model_validate_json(cam_file.read_text()).intrinsics)
        if in_gripper:
            robot = p / "robot.json" if p.is_dir() else None
            if robot is None or not robot.exists():
                raise ConfigError(
                    f"--gripper needs the TCP pose of each image: {item} has no robot.json (capture with --robot HOST)"
                )
            tcps.append(GripperState.model_validate(json.loads(robot.read_text())["gripper"]).pose.as_matrix())
    if any(K != Ks[0] for K in Ks):
        raise ConfigError("the images have different intrinsics: calibrate one camera mode at a time")
    if in_gripper:
        result = cal.calibrate_board_in_gripper(rgbs, Ks[0], board, tcps, warn_px=warn_px)
    else:
        try:
            x, y, z, yaw = (float(v) for v in board_pose.split(","))
        except ValueError as exc:
            raise ConfigError(f"--board-pose is x,y,z,yaw_deg, got {board_pose!r}") from exc
        result = cal.calibrate_board_on_table(
            rgbs, Ks[0], board, cal.board_pose_on_table((x, y, z), yaw), warn_px=warn_px
        )
    result.save(out_path)
    summary = {"ok": True, "out": str(out_path), **result.to_json()}
    human = (
        f"wrote {out_path}: {result.corners} corners in {result.images} image(s), reprojection error "
        f"{result.reprojection_error_px:.2f} px, camera at {np.round(result.T_world_cam[:3, 3], 3).tolist()} m"
        + "".join(f"\nwarning: {w}" for w in result.warnings)
    )
    emit(summary, as_json, human)
