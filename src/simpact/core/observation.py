"""``Observation``: one calibrated RGB-D frame, the instruction and the robot's proprioception.

This is the input of the whole system, from the lab or from a real camera. On disk it is a directory
(documented in docs/observation_format.md):

    rgb.png            8-bit RGB, H x W
    depth.npy          float32 metres, H x W (or depth.png: 16-bit millimetres); 0 or NaN = missing
    camera.json        {"intrinsics": {fx, fy, cx, cy, width, height}, "T_world_cam": 4x4, "name": ...}
    instruction.txt    the language instruction
    robot.json         {"gripper": {"pose": {...}, "width_m": ...}, "workspace": {...}, "base_pose": {...}}

``base_pose`` (optional) is the robot base in the world frame; its x axis is the robot's forward, the direction
"forward", "left" and "right" in instructions refer to. Without it the world frame's +x is taken as forward.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from PIL import Image
from pydantic import ValidationError

from simpact.core.types import CameraIntrinsics, CameraSpec, GripperState, Pose, WorkspaceLimits
from simpact.errors import ObservationError

# A depth image whose valid median exceeds this is almost surely millimetres passed as metres.
_MAX_PLAUSIBLE_DEPTH_M = 20.0


def _check_extrinsics(T, where) -> None:
    """A clear ObservationError for a missing, non-4x4 or non-rigid T_world_cam (before pydantic sees it)."""
    try:
        M = np.array(T, dtype=float)
    except (TypeError, ValueError):
        M = np.zeros(0)
    if M.shape != (4, 4) or not np.all(np.isfinite(M)):
        raise ObservationError(f"{where}: T_world_cam must be a finite 4x4 camera-to-world matrix, got {T!r:.80}")
    R = M[:3, :3]
    if not (
        np.allclose(R.T @ R, np.eye(3), atol=1e-3)
        and abs(np.linalg.det(R) - 1) < 1e-3
        and np.allclose(M[3], [0, 0, 0, 1], atol=1e-3)
    ):
        det = float(np.linalg.det(R))
        raise ObservationError(
            f"{where}: T_world_cam is not rigid (det R = {det:.3f}; needs an orthonormal rotation with det +1 and "
            "last row 0 0 0 1): pass camera-to-world in metres, not a projection, scaled or mirrored matrix"
        )


def camera_from_arrays(
    K: np.ndarray, T_world_cam: np.ndarray, width: int, height: int, name: str = "main"
) -> CameraSpec:
    """A CameraSpec from a 3x3 intrinsic matrix and a 4x4 T_world_cam, with ObservationError on bad input."""
    K = np.asarray(K, dtype=float)
    if K.shape != (3, 3):
        raise ObservationError(f"K must be a 3x3 intrinsic matrix, got shape {K.shape}")
    _check_extrinsics(T_world_cam, "T_world_cam")
    try:
        intr = CameraIntrinsics(fx=K[0, 0], fy=K[1, 1], cx=K[0, 2], cy=K[1, 2], width=width, height=height)
    except ValidationError as exc:
        raise ObservationError(f"invalid intrinsics: {exc.errors()[0]['msg']}") from exc
    return CameraSpec.from_matrix(intr, np.asarray(T_world_cam, float), name)


@dataclass(frozen=True, eq=False)
class Observation:
    rgb: np.ndarray  # (H, W, 3) uint8
    depth_m: np.ndarray  # (H, W) float32 metres; NaN where missing
    camera: CameraSpec
    instruction: str
    gripper: GripperState
    workspace: WorkspaceLimits = field(default_factory=WorkspaceLimits)
    robot_base: Pose | None = None  # the robot base in the world frame (x = forward); None: world +x is forward

    def __post_init__(self) -> None:
        rgb, depth = self.rgb, self.depth_m
        K = self.camera.intrinsics
        if not isinstance(rgb, np.ndarray) or rgb.ndim != 3 or rgb.shape[2] != 3:
            raise ObservationError(
                f"rgb must be an (H, W, 3) array, got shape {getattr(rgb, 'shape', None)}; "
                "drop the alpha channel or convert greyscale to RGB"
            )
        if rgb.dtype != np.uint8:
            raise ObservationError(f"rgb must be uint8 (0..255), got {rgb.dtype}")
        if depth is None or not isinstance(depth, np.ndarray):
            raise ObservationError("depth is missing: simpact needs an aligned depth image in metres (depth.npy)")
        if depth.ndim != 2:
            raise ObservationError(f"depth must be (H, W), got shape {depth.shape}")
        if depth.shape != rgb.shape[:2]:
            raise ObservationError(
                f"depth shape {depth.shape} differs from rgb shape {rgb.shape[:2]}: align depth to the colour image"
            )
        if (K.height, K.width) != rgb.shape[:2]:
            raise ObservationError(
                f"intrinsics are for a {K.width}x{K.height} image but the image is {rgb.shape[1]}x{rgb.shape[0]}; "
                "scale fx, fy, cx, cy with the image or use the matching calibration"
            )
        d = depth.astype(np.float32, copy=True)
        d[~np.isfinite(d) | (d <= 0)] = np.nan
        valid = d[np.isfinite(d)]
        if valid.size == 0:
            raise ObservationError("depth has no valid pixel (all zero or NaN): check the depth stream")
        if float(valid.max()) > 1000.0 and float(np.median(valid)) <= _MAX_PLAUSIBLE_DEPTH_M:
            raise ObservationError(
                f"depth reaches {float(valid.max()):.0f}: depth must be in metres; mark missing depth as 0 or NaN, "
                "not as a large sentinel value"
            )
        med = float(np.median(valid))
        if med > _MAX_PLAUSIBLE_DEPTH_M:
            raise ObservationError(
                f"median depth is {med:.0f}, which looks like millimetres: depth must be in metres "
                "(divide by 1000, or save it as a 16-bit depth.png in millimetres)"
            )
        object.__setattr__(self, "depth_m", d)
        if not self.instruction.strip():
            raise ObservationError("the instruction is empty")

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        return self.rgb.shape[1], self.rgb.shape[0]

    def points_world(self) -> np.ndarray:
        """Back-projected depth as world-frame points (H, W, 3); NaN where depth is missing."""
        P = self.camera.intrinsics.backproject(self.depth_m)
        T = self.camera.T
        return P @ T[:3, :3].T + T[:3, 3]

    # --- files -------------------------------------------------------------------------------------------
    def save(self, directory: str | Path) -> Path:
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        Image.fromarray(self.rgb).save(d / "rgb.png")
        np.save(d / "depth.npy", np.nan_to_num(self.depth_m, nan=0.0).astype(np.float32))
        (d / "camera.json").write_text(self.camera.model_dump_json(indent=1))
        (d / "instruction.txt").write_text(self.instruction.strip() + "\n")
        robot = {
            "gripper": self.gripper.model_dump(mode="json"),
            "workspace": self.workspace.model_dump(mode="json", exclude_none=True),
        }
        if self.robot_base is not None:
            robot["base_pose"] = self.robot_base.model_dump(mode="json")
        (d / "robot.json").write_text(json.dumps(robot, indent=1))
        return d

    @classmethod
    def load(cls, directory: str | Path) -> Observation:
        d = Path(directory)
        if not d.is_dir():
            raise ObservationError(f"{d} is not an observation directory (see docs/observation_format.md)")
        need = ["rgb.png", "camera.json", "instruction.txt", "robot.json"]
        missing = [n for n in need if not (d / n).exists()]
        if not (d / "depth.npy").exists() and not (d / "depth.png").exists():
            missing.append("depth.npy (float32 metres) or depth.png (16-bit millimetres)")
        if missing:
            raise ObservationError(f"{d} lacks {', '.join(missing)} (see docs/observation_format.md)")
        rgb = np.asarray(Image.open(d / "rgb.png").convert("RGB"))
        if (d / "depth.npy").exists():
            depth = np.load(d / "depth.npy").astype(np.float32)
        else:
            raw = np.asarray(Image.open(d / "depth.png"))
            if raw.dtype not in (np.uint16, np.int32, np.uint32):
                raise ObservationError(f"depth.png must be 16-bit millimetres, got {raw.dtype}")
            depth = raw.astype(np.float32) / 1000.0
        try:
            cam_raw = json.loads((d / "camera.json").read_text())
            _check_extrinsics(cam_raw.get("T_world_cam") if isinstance(cam_raw, dict) else None, d / "camera.json")
            camera = CameraSpec.model_validate(cam_raw)
            robot = json.loads((d / "robot.json").read_text())
            gripper = GripperState.model_validate(robot["gripper"])
            workspace = WorkspaceLimits.model_validate(robot.get("workspace", {}))
            base = Pose.model_validate(robot["base_pose"]) if robot.get("base_pose") is not None else None
        except (ValidationError, KeyError, json.JSONDecodeError) as exc:
            raise ObservationError(f"{d}: invalid camera.json or robot.json: {exc}") from exc
        instruction = (d / "instruction.txt").read_text(encoding="utf-8").strip()
        if not instruction:
            raise ObservationError(
                f"{d / 'instruction.txt'} is empty: write the task's instruction in it, one line "
                "(e.g. 'Push the carton forward without toppling it.')"
            )
        return cls(
            rgb=rgb,
            depth_m=depth,
            camera=camera,
            instruction=instruction,
            gripper=gripper,
            workspace=workspace,
            robot_base=base,
        )
