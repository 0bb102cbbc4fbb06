"""Camera-to-robot calibration with a ChArUco board and OpenCV (``pip install 'simpact[calibration]'``).

Two set-ups, one result, ``T_world_cam`` (camera-to-world, OpenCV camera axes, docs/observation_format.md):

- **Board on the table** (:func:`calibrate_board_on_table`): the board lies at a measured pose ``T_world_board``
  (e.g. its origin corner and x edge touched with the TCP). Every detected corner of every image is a known
  world point, and one PnP over all of them gives the camera pose.
- **Board in the gripper, eye-to-hand** (:func:`calibrate_board_in_gripper`): the gripper holds the board at
  several poses ``T_world_tcp``; the board's mount on the hand is unknown. OpenCV's hand-eye solver gives the
  camera in the robot base frame and the mount, then both are refined on every corner's reprojection error.

The board frame is OpenCV's: origin at the board's first chessboard corner, x along ``squares_x``, y along
``squares_y`` (down the printed image), z = x cross y, into the board (a board lying face up has z pointing
down). Detected corners are converted to simpact's pixel convention (a pixel's centre at u + 0.5) so the
observation's intrinsics apply unchanged. The reprojection error is the RMS over all corners, in pixels; above
``warn_px`` the result carries a warning (usually: wrong intrinsics, a bent board, a wrong square size).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydantic import Field

from simpact._optional import require
from simpact.core import geometry as geo
from simpact.core.types import CameraIntrinsics, Frozen
from simpact.errors import ConfigError, SimpactError

WARN_PX = 1.0


class CalibrationError(SimpactError, RuntimeError):
    """The board was not found often enough, or the solve failed; the message says what to change."""


class CharucoBoard(Frozen):
    """The printed board: squares across and down, square and marker sides in metres, the ArUco dictionary."""

    squares_x: int = Field(7, ge=3)
    squares_y: int = Field(5, ge=3)
    square_m: float = Field(0.04, gt=0.0)
    marker_m: float = Field(0.03, gt=0.0)
    dictionary: str = "DICT_4X4_100"

    def cv(self):
        cv2 = require("cv2", "ChArUco calibration")
        if not hasattr(cv2.aruco, self.dictionary):
            raise ConfigError(f"unknown ArUco dictionary {self.dictionary!r}; e.g. DICT_4X4_100, DICT_5X5_100")
        if self.marker_m >= self.square_m:
            raise ConfigError(f"marker_m={self.marker_m} must be smaller than square_m={self.square_m}")
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard((self.squares_x, self.squares_y), self.square_m, self.marker_m, d)

    @property
    def size_m(self) -> tuple[float, float]:
        return self.squares_x * self.square_m, self.squares_y * self.square_m

    def image(self, px_per_square: int = 200) -> np.ndarray:
        """The board as a grey (H, W) uint8 image, edge to edge, for printing (at 100 % scale) or texturing."""
        return self.cv().generateImage((self.squares_x * px_per_square, self.squares_y * px_per_square), marginSize=0)


@dataclass(frozen=True)
class Calibration:
    """The result: ``T_world_cam`` (4x4, camera-to-world, OpenCV axes) and how well it fits."""

    T_world_cam: np.ndarray
    reprojection_error_px: float
    images: int
    corners: int
    mode: str
    board: CharucoBoard
    T_tcp_board: np.ndarray | None = None
    per_image_error_px: tuple[float, ...] = ()
    warnings: tuple[str, ...] = field(default_factory=tuple)

    def to_json(self) -> dict:
        out = {
            "T_world_cam": np.round(self.T_world_cam, 9).tolist(),
            "reprojection_error_px": round(self.reprojection_error_px, 4),
            "images": self.images,
            "corners": self.corners,
            "mode": self.mode,
            "board": self.board.model_dump(),
            "per_image_error_px": [round(e, 4) for e in self.per_image_error_px],
            "warnings": list(self.warnings),
        }
        if self.T_tcp_board is not None:
            out["T_tcp_board"] = np.round(self.T_tcp_board, 9).tolist()
        return out

    def save(self, path: str | Path) -> Path:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(self.to_json(), indent=1))
        return p


def load_calibration(path: str | Path) -> Calibration:
    """A calibration file written by :meth:`Calibration.save` (``simpact calibrate``); only T_world_cam is needed."""
    p = Path(path).expanduser()
    try:
        d = json.loads(p.read_text())
        T = np.asarray(d["T_world_cam"], float)
    except (OSError, KeyError, ValueError, TypeError) as exc:
        raise ConfigError(f"{p} is not a calibration file (needs 'T_world_cam', 4x4): {exc}") from exc
    if T.shape != (4, 4) or not geo.is_rigid_transform(T, atol=1e-6):
        raise ConfigError(f"{p}: T_world_cam must be a rigid 4x4 camera-to-world transform")
    return Calibration(
        T_world_cam=T,
        reprojection_error_px=float(d.get("reprojection_error_px", float("nan"))),
        images=int(d.get("images", 0)),
        corners=int(d.get("corners", 0)),
        mode=str(d.get("mode", "?")),
        board=CharucoBoard.model_validate(d.get("board", {})),
        warnings=tuple(d.get("warnings", ())),
    )


@dataclass(frozen=True)
class Detection:
    """ChArUco corners found in one image: pixel coordinates (N, 2) in simpact's convention, board points (N, 3)."""

    pixels: np.ndarray
    board_points: np.ndarray
    ids: np.ndarray


def detect(rgb: np.ndarray, board: CharucoBoard, min_corners: int = 6) -> Detection | None:
    """The board's inner corners in an image, refined to sub-pixel; None if fewer than ``min_corners``."""
    cv2 = require("cv2", "ChArUco calibration")
    gray = cv2.cvtColor(np.ascontiguousarray(rgb, np.uint8), cv2.COLOR_RGB2GRAY) if rgb.ndim == 3 else rgb
    cb = board.cv()
    corners, ids, _, _ = cv2.aruco.CharucoDetector(cb).detectBoard(gray)
    if ids is None or len(ids) < min_corners:
        return None
    corners = cv2.cornerSubPix(
        gray,
        corners.astype(np.float32),
        (5, 5),
        (-1, -1),
        (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4),
    )
    ids = ids.reshape(-1)
    pts = np.asarray(cb.getChessboardCorners(), float)[ids]
    return Detection(pixels=corners.reshape(-1, 2).astype(float) + 0.5, board_points=pts, ids=ids)


def _pnp(points_world: np.ndarray, pixels: np.ndarray, K: CameraIntrinsics) -> np.ndarray:
    """T_cam_world from world points (N, 3) and their pixels (N, 2), refined by Levenberg-Marquardt."""
    cv2 = require("cv2", "ChArUco calibration")
    obj, img = points_world.astype(np.float64), pixels.astype(np.float64)
    ok, rvec, tvec = cv2.solvePnP(obj, img, K.K, None, flags=cv2.SOLVEPNP_SQPNP)
    if not ok:
        raise CalibrationError("solvePnP found no camera pose: check the board's size and the intrinsics")
    rvec, tvec = cv2.solvePnPRefineLM(
        obj, img, K.K, None, rvec, tvec, (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 200, 1e-12)
    )
    return geo.make_transform(cv2.Rodrigues(rvec)[0], tvec.reshape(3))


def _rms(T_cam_world: np.ndarray, points_world: np.ndarray, pixels: np.ndarray, K: CameraIntrinsics) -> float:
    pc = geo.transform_points(T_cam_world, points_world)
    return float(np.sqrt(np.mean(np.sum((K.project(pc) - pixels) ** 2, axis=1))))


def _detections(images: Sequence[np.ndarray], board: CharucoBoard) -> list[Detection | None]:
    dets = [detect(im, board) for im in images]
    if not any(d is not None for d in dets):
        raise CalibrationError(
            f"the ChArUco board ({board.squares_x} x {board.squares_y} squares, "
            f"{board.dictionary}) was found in none of the {len(images)} image(s): check the "
            "board's parameters, the lighting and that the whole board is in view"
        )
    return dets


def _warnings(rms: float, per_image: list[float], skipped: int, warn_px: float) -> tuple[str, ...]:
    w = []
    if rms > warn_px:
        w.append(
            f"reprojection error {rms:.2f} px is above {warn_px} px: check the intrinsics, the board's square "
            "size and that it lies flat"
        )
    if skipped:
        w.append(f"the board was not found in {skipped} image(s); they were left out")
    return tuple(w)


def calibrate_board_on_table(
    images: Sequence[np.ndarray],
    K: CameraIntrinsics,
    board: CharucoBoard,
    T_world_board: Sequence[np.ndarray] | np.ndarray,
    warn_px: float = WARN_PX,
) -> Calibration:
    """A fixed camera and a board at known poses (one per image, or one for all): one PnP over every corner."""
    poses = (
        [np.asarray(T_world_board, float)] * len(images)
        if np.ndim(T_world_board) == 2
        else [np.asarray(T, float) for T in T_world_board]
    )
    if len(poses) != len(images):
        raise ConfigError(f"{len(images)} image(s) but {len(poses)} board pose(s): give one pose, or one per image")
    dets = _detections(images, board)
    used = [(d, T) for d, T in zip(dets, poses) if d is not None]
    P = np.concatenate([geo.transform_points(T, d.board_points) for d, T in used])
    px = np.concatenate([d.pixels for d, _ in used])
    T_cam_world = _pnp(P, px, K)
    per = [_rms(T_cam_world, geo.transform_points(T, d.board_points), d.pixels, K) for d, T in used]
    rms = _rms(T_cam_world, P, px, K)
    return Calibration(
        T_world_cam=geo.invert_transform(T_cam_world),
        reprojection_error_px=rms,
        images=len(used),
        corners=len(px),
        mode="table",
        board=board,
        per_image_error_px=tuple(per),
        warnings=_warnings(rms, per, len(images) - len(used), warn_px),
    )


def calibrate_board_in_gripper(
    images: Sequence[np.ndarray],
    K: CameraIntrinsics,
    board: CharucoBoard,
    T_world_tcp: Sequence[np.ndarray],
    warn_px: float = WARN_PX,
) -> Calibration:
    """Eye-to-hand: a fixed camera, the board held by the gripper at several poses (at least 3, with turns about
    different axes). Solves the camera in the robot base frame and the board's mount on the hand."""
    cv2 = require("cv2", "ChArUco calibration")
    if len(images) != len(T_world_tcp) or len(images) < 3:
        raise ConfigError(
            f"eye-to-hand calibration needs one TCP pose per image and at least 3 images, got "
            f"{len(images)} image(s) and {len(T_world_tcp)} pose(s)"
        )
    dets = _detections(images, board)
    used = [(d, np.asarray(T, float)) for d, T in zip(dets, T_world_tcp) if d is not None]
    if len(used) < 3:
        raise CalibrationError(f"the board was found in only {len(used)} image(s); eye-to-hand needs 3 or more")
    T_cam_board = [_pnp(d.board_points, d.pixels, K) for d, _ in used]
    # Eye-to-hand through OpenCV's eye-in-hand solver: feed base-to-gripper instead of gripper-to-base.
    T_tcp_world = [geo.invert_transform(T) for _, T in used]
    R, t = cv2.calibrateHandEye(
        [T[:3, :3] for T in T_tcp_world],
        [T[:3, 3] for T in T_tcp_world],
        [T[:3, :3] for T in T_cam_board],
        [T[:3, 3] for T in T_cam_board],
        method=cv2.CALIB_HAND_EYE_PARK,
    )
    T_world_cam = geo.make_transform(R, t.reshape(3))
    mounts = [geo.invert_transform(Tw) @ T_world_cam @ Tc for (_, Tw), Tc in zip(used, T_cam_board)]
    T_world_cam, T_tcp_board = _refine_eye_to_hand(T_world_cam, _mean_transform(mounts), used, K)
    T_cam_world = geo.invert_transform(T_world_cam)
    per = [_rms(T_cam_world, geo.transform_points(Tw @ T_tcp_board, d.board_points), d.pixels, K) for d, Tw in used]
    P = np.concatenate([geo.transform_points(Tw @ T_tcp_board, d.board_points) for d, Tw in used])
    px = np.concatenate([d.pixels for d, _ in used])
    rms = _rms(T_cam_world, P, px, K)
    return Calibration(
        T_world_cam=T_world_cam,
        reprojection_error_px=rms,
        images=len(used),
        corners=len(px),
        mode="gripper",
        board=board,
        T_tcp_board=T_tcp_board,
        per_image_error_px=tuple(per),
        warnings=_warnings(rms, per, len(images) - len(used), warn_px),
    )


def _refine_eye_to_hand(T_world_cam, T_tcp_board, used, K: CameraIntrinsics):
    """Both unknowns refined together by least squares on every corner's reprojection error (the hand-eye solve
    treats each image's PnP pose as exact; this weighs the corners instead)."""
    from scipy.optimize import least_squares
    from scipy.spatial.transform import Rotation

    def unpack(x):
        return (
            geo.make_transform(Rotation.from_rotvec(x[:3]).as_matrix(), x[3:6]),
            geo.make_transform(Rotation.from_rotvec(x[6:9]).as_matrix(), x[9:12]),
        )

    def residuals(x):
        Twc, Ttb = unpack(x)
        Tcw = geo.invert_transform(Twc)
        return np.concatenate(
            [(K.project(geo.transform_points(Tcw @ Tw @ Ttb, d.board_points)) - d.pixels).ravel() for d, Tw in used]
        )

    x0 = np.concatenate(
        [
            Rotation.from_matrix(T_world_cam[:3, :3]).as_rotvec(),
            T_world_cam[:3, 3],
            Rotation.from_matrix(T_tcp_board[:3, :3]).as_rotvec(),
            T_tcp_board[:3, 3],
        ]
    )
    return unpack(least_squares(residuals, x0, method="lm", xtol=1e-12, ftol=1e-12).x)


def _mean_transform(Ts: Sequence[np.ndarray]) -> np.ndarray:
    """The chordal mean of rigid transforms (rotation projected back onto SO(3))."""
    R = sum(T[:3, :3] for T in Ts)
    U, _, Vt = np.linalg.svd(R)
    Rm = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
    return geo.make_transform(Rm, np.mean([T[:3, 3] for T in Ts], axis=0))


def board_pose_on_table(origin_xyz: Sequence[float], yaw_deg: float = 0.0) -> np.ndarray:
    """T_world_board for a board lying face up on a level table: its origin corner at ``origin_xyz`` (world
    frame, metres), its x edge at ``yaw_deg`` from world x; its z axis then points down."""
    yaw = np.radians(yaw_deg)
    R = geo.quat_to_matrix(geo.yaw_quat(yaw)) @ np.diag([1.0, -1.0, -1.0])
    return geo.make_transform(R, np.asarray(origin_xyz, float))
