"""The table frame of an observation, measured from its depth, and the checks that every part agrees with it.

:func:`estimate_table_frame` fits the table plane (RANSAC, ``segment.fit_table_plane``) to the back-projected
depth and builds the planning frame (``simpact.core.frames.TableFrame``: z = 0 on the table, x along the robot
base's forward). A camera given in another convention shows up here first, so the errors name the conventions:
a world-to-camera matrix, OpenGL axes, a world frame that is not z-up. :func:`check_frame` then checks that the
gripper, the workspace and the camera of the observation, moved into that frame, agree with the table.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from simpact.core.frames import TableFrame
from simpact.core.observation import Observation
from simpact.errors import ObservationError, PerceptionError
from simpact.perception import surfaces
from simpact.perception.segment import Plane, fit_table_plane
from simpact.perception.segment.robot_mask import robot_points
from simpact.vlm.protocol import VLMBackend

MAX_TABLE_TILT_DEG = 10.0  # beyond this the world frame is not z-up, or T_world_cam is wrong
CONVENTIONS = (
    "T_world_cam must be camera-to-world (invert a world-to-camera matrix) with OpenCV axes "
    "(x right, y down, z forward; from OpenGL axes use T @ diag(1, -1, -1, 1)) in a right-handed world "
    "frame whose z points up (see docs/observation_format.md)"
)


def _points_cam(observation: Observation, stride: int = 2) -> np.ndarray:
    """Back-projected depth in the camera's own frame (N, 3): the same numbers whichever world frame the camera
    is given in, so the plane found (and the table frame) does not depend on that choice, not even in its bits."""
    P = observation.camera.intrinsics.backproject(observation.depth_m)[::stride, ::stride].reshape(-1, 3)
    return P[np.all(np.isfinite(P), axis=1)]


def estimate_table_frame(observation: Observation, *, seed: int = 0, vlm: VLMBackend | None = None) -> TableFrame:
    """The planning frame of ``observation``: the support plane measured from its depth, x along the robot base's
    forward (world +x without a base pose). The support is the largest horizontal plane where the workspace
    reaches down to it (a table); otherwise the plane it does reach with things standing on it (a bin's floor with
    the floor of the room in view; ``surfaces.choose_support``), ``vlm`` deciding between planes that fit alike.
    Raises ``ObservationError`` naming the camera conventions when no plane is found below the camera, and
    listing the planes found when none fits the workspace."""
    P = _points_cam(observation)
    if len(P) < 100:
        raise ObservationError("too few valid depth points to find the table: check the depth image")
    T = observation.camera.T
    R, cam = T[:3, :3], T[:3, 3]
    up_cam = R.T @ np.array([0.0, 0.0, 1.0])  # the world's up in the camera frame
    try:
        plane_c, _ = fit_table_plane(P, max_tilt_deg=MAX_TABLE_TILT_DEG, seed=seed, up=up_cam)
    except PerceptionError:
        plane_c = None
    if plane_c is None or plane_c.inlier_fraction < 0.05:
        try:  # what is the dominant plane, then? Its tilt tells which convention is off.
            any_c, _ = fit_table_plane(P, max_tilt_deg=89.0, seed=seed, up=up_cam)
            tilt_any = float(np.degrees(np.arccos(np.clip(abs(float(R @ any_c.normal @ [0.0, 0.0, 1.0])), 0, 1))))
            tilt = f"the dominant plane in the depth is {tilt_any:.0f} deg from horizontal"
        except PerceptionError:
            tilt = "the depth has no dominant plane"
        raise ObservationError(
            f"no table found: {tilt} in the world frame (a table must be within "
            f"{MAX_TABLE_TILT_DEG:.0f} deg of horizontal). {CONVENTIONS}"
        )
    plane = _to_world(plane_c, R, cam)
    _check_below_camera(observation, plane)  # a convention error shows on the dominant plane: name it first
    lo, hi = workspace_box_world(observation)
    if not _reaches(plane, lo, hi):
        plane = _support_plane(observation, P, R, cam, up_cam, lo, hi, seed=seed, vlm=vlm)
        _check_below_camera(observation, plane)
    return TableFrame.from_plane(plane.normal, plane.offset_m, observation.robot_base)


def _check_below_camera(observation: Observation, plane: Plane) -> None:
    cam = observation.camera.T[:3, 3]
    table_at_cam = float(plane.z_at(cam[None, :2])[0])
    if table_at_cam >= cam[2] - 0.02:
        raise ObservationError(
            f"the table plane (z = {table_at_cam:.3f} m under the camera) is not below the camera "
            f"(z = {cam[2]:.3f} m): the depth points lie above or behind it. {CONVENTIONS}"
        )
    axis = observation.camera.T[:3, 2]
    if axis @ plane.normal > 0:
        raise ObservationError(
            f"the camera's optical axis points away from the table ({np.round(axis, 3).tolist()} "
            f"in the world frame). {CONVENTIONS}"
        )


def _to_world(plane_c: Plane, R: np.ndarray, cam: np.ndarray) -> Plane:
    n_w = R @ plane_c.normal  # the plane in the world frame: n . x = offset
    return Plane(
        normal=n_w,
        offset_m=float(plane_c.offset_m + n_w @ cam),
        inlier_fraction=plane_c.inlier_fraction,
        residual_m=plane_c.residual_m,
    )


def workspace_box_world(observation: Observation) -> tuple[np.ndarray, np.ndarray]:
    """The world-frame axis-aligned bounds (lo, hi) of the observation's workspace box (turned boxes included)."""
    ws = observation.workspace
    corners = np.array([[x, y, z] for x in ws.x for y in ws.y for z in ws.z], float)
    if ws.frame is not None:
        corners = corners @ ws.frame.as_matrix()[:3, :3].T + np.asarray(ws.frame.position, float)
    return corners.min(0), corners.max(0)


def _reaches(plane: Plane, lo: np.ndarray, hi: np.ndarray) -> bool:
    return surfaces.reaches(float(plane.z_at(((lo[:2] + hi[:2]) / 2)[None, :])[0]), lo, hi)


def _support_plane(
    observation: Observation,
    P_cam: np.ndarray,
    R: np.ndarray,
    cam: np.ndarray,
    up_cam: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    *,
    seed: int,
    vlm: VLMBackend | None,
) -> Plane:
    """The largest plane does not meet the workspace (the floor beside a table, under bins on stands): the plane
    among the others that does, the VLM choosing where two fit alike."""
    P_world = P_cam @ R.T + cam
    off_robot = ~robot_points(P_world, observation.gripper)  # the palm's top is level too, but no support
    found = surfaces.find_surfaces(P_cam[off_robot], up=up_cam, max_tilt_deg=MAX_TABLE_TILT_DEG, seed=seed)
    world = [replace(s, plane=_to_world(s.plane, R, cam)) for s in found]
    try:
        choice = surfaces.choose_support(world, P_world[off_robot], lo, hi)
    except PerceptionError as exc:
        raise ObservationError(str(exc)) from exc
    if choice.ambiguous:
        choice = surfaces.ask_support(observation, choice, vlm)
    return choice.support.plane


def check_frame(observation_table: Observation, frame: TableFrame, *, tolerance_m: float = 0.01) -> None:
    """Refuse an observation (already in the table frame) whose parts disagree about the frame: a gripper below
    the table or outside the workspace, a workspace that does not reach the table, a camera under the table.
    Each error names the part and the world-frame numbers, so the file to fix is clear."""
    g = np.asarray(observation_table.gripper.pose.position, float)
    ws = observation_table.workspace
    z0 = float(frame.T_world_table[2, 3])
    to_w = frame.point_to_world
    if g[2] < -tolerance_m:
        raise ObservationError(
            f"the gripper (robot.json, world {np.round(to_w(g), 3).tolist()}) is {-g[2] * 100:.1f} cm below the "
            f"table top the camera sees (world z = {z0:.3f} m): robot.json's gripper pose and camera.json's "
            "T_world_cam are in different frames"
        )
    if ws.z[1] < 0.02 or ws.z[0] > 0.05:
        raise ObservationError(
            f"the workspace (robot.json) spans {ws.z[0]:+.3f} to {ws.z[1]:+.3f} m above the table top the camera "
            f"sees (world z = {z0:.3f} m), so no motion near the table is allowed: robot.json's workspace and "
            "camera.json's T_world_cam are in different frames"
        )
    lo, hi = np.array([ws.x[0], ws.y[0], ws.z[0]]), np.array([ws.x[1], ws.y[1], ws.z[1]])
    violation = ws.violation(g)
    if violation is not None and float(np.linalg.norm(g - np.clip(g, lo, hi))) > tolerance_m:
        raise ObservationError(
            f"the gripper's start pose is outside the workspace ({violation}, in the planning frame; world "
            f"{np.round(to_w(g), 3).tolist()}): fix robot.json's gripper pose or workspace before planning"
        )
    cam = observation_table.camera.T[:3, 3]
    if cam[2] < 0.05:
        raise ObservationError(f"the camera is {cam[2] * 100:.1f} cm above the table it sees: {CONVENTIONS}")
