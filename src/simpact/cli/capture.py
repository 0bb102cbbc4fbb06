"""``simpact capture --out DIR``: one averaged, aligned RGB-D frame from a RealSense (or a recording) written as
an observation directory with the calibrated T_world_cam, the instruction and the robot's state."""

from __future__ import annotations

import json
from pathlib import Path

import click

from simpact.cli._common import emit, handle_errors, json_option


@click.command("capture")
@click.option(
    "--out", "out_dir", required=True, type=click.Path(file_okay=False), help="Observation directory to write."
)
@click.option(
    "--bag",
    "source",
    default=None,
    type=click.Path(exists=True, dir_okay=False),
    help="Read a recording (.db3 or .bag) instead of the live camera (default: the live camera).",
)
@click.option(
    "--calibration",
    default=None,
    type=click.Path(exists=True, dir_okay=False),
    help="The T_world_cam file `simpact calibrate` wrote (default: none; the capture is then in the camera frame).",
)
@click.option(
    "--instruction",
    default=None,
    help="The task's instruction (instruction.txt; default: none, written later by hand).",
)
@click.option(
    "--robot",
    "robot_host",
    default=None,
    help="Read the TCP pose and width from the Franka at this host (default: no robot).",
)
@click.option(
    "--robot-state",
    default=None,
    type=click.Path(exists=True, dir_okay=False),
    help="A robot.json to copy instead (gripper, workspace, base_pose; default: none).",
)
@click.option("--frames", default=5, show_default=True, help="Depth frames averaged.")
@click.option("--width", default=640, show_default=True, help="Image width in pixels.")
@click.option("--height", default=480, show_default=True, help="Image height in pixels.")
@click.option("--fps", default=30, show_default=True, help="Camera frame rate.")
@click.option(
    "--hole-filling",
    default="farthest",
    show_default=True,
    type=click.Choice(["off", "left", "farthest", "nearest"]),
    help="The camera's hole-filling filter.",
)
@click.option("--spatial-filter", is_flag=True, help="Also run the camera's edge-preserving spatial filter.")
@click.option("--serial", default=None, help="Which camera, when several are plugged in (default: the only one).")
@json_option
@handle_errors
def capture(
    out_dir,
    source,
    calibration,
    instruction,
    robot_host,
    robot_state,
    frames,
    width,
    height,
    fps,
    hole_filling,
    spatial_filter,
    serial,
    as_json,
):
    """Capture one observation (docs/real_robot.md). Without --calibration, --instruction and a robot state it
    writes the images and intrinsics only, which is what `simpact calibrate` needs."""
    from simpact.errors import ConfigError
    from simpact.robot.realsense import CaptureConfig, RealSenseCamera, write_capture

    if robot_host and robot_state:
        raise ConfigError("give --robot HOST or --robot-state FILE, not both")
    cfg = CaptureConfig(
        frames=frames,
        width=width,
        height=height,
        fps=fps,
        hole_filling=hole_filling,
        spatial_filter=spatial_filter,
        source=source,
        serial=serial,
    )
    T = None
    if calibration:
        from simpact.robot.calibration import load_calibration

        T = load_calibration(calibration).T_world_cam
    robot = json.loads(Path(robot_state).read_text()) if robot_state else None
    if robot_host:
        from simpact.robot.franka import make_franka

        world = make_franka(instruction or "capture", host=robot_host, camera="none", calibration=None, dry_run=True)
        try:
            robot = {
                "gripper": world.gripper_state().model_dump(mode="json"),
                "workspace": world.limits.effective_workspace().model_dump(mode="json"),
                "base_pose": {"position": [0, 0, 0], "quat_wxyz": [1, 0, 0, 0]},
            }
        finally:
            world.close()
    with RealSenseCamera(cfg) as cam:
        frame = cam.capture()
    summary = write_capture(frame, out_dir, T_world_cam=T, instruction=instruction, robot=robot)
    held = (
        "complete observation"
        if summary["complete"]
        else "images and intrinsics; missing: " + ", ".join(summary["missing"])
    )
    human = (
        f"wrote {summary['out']} ({held}), {summary['frames_averaged']} frames averaged, "
        f"{summary['valid_depth_fraction']:.0%} of pixels with depth"
    )
    if summary["gripper"]:
        g = summary["gripper"]
        human += f"\nTCP at {g['pose']['position']} m, quat_wxyz {g['pose']['quat_wxyz']}, width {g['width_m']:.3f} m"
    emit(summary, as_json, human)
