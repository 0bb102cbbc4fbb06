"""The lab's tripod camera and a RealSense-like depth noise model."""

from __future__ import annotations

import numpy as np

from simpact.core.types import CameraIntrinsics, CameraSpec

# D435-like colour intrinsics at 640x480 (about 69 x 42 degrees field of view would be the depth sensor; the
# colour sensor is narrower). We keep the principal point at the image centre.
D435_640 = dict(fx=605.0, fy=605.0, cx=320.0, cy=240.0, width=640, height=480)


def tripod_camera(rng: np.random.Generator, target_xy=(0.5, 0.0), name: str = "tripod") -> CameraSpec:
    """A camera on a tripod in front of the robot, looking down at the table at about 40-50 degrees."""
    tx, ty = target_xy
    eye = np.array([tx + 0.62, ty + rng.uniform(-0.06, 0.06), 0.62]) + rng.normal(0, 0.015, 3)
    target = np.array([tx - 0.02, ty, 0.0]) + np.append(rng.normal(0, 0.01, 2), 0.0)
    return CameraSpec.look_at(eye, target, CameraIntrinsics(**D435_640), name=name)


def add_depth_noise(depth_m: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Axial noise growing with distance (sigma = 1 mm + 2 mm/m^2 z^2), 1 mm quantization, pixels dropped at
    depth edges (half of them) and at random (0.3 %): what a D435 at 0.5-1 m gives. Missing depth is 0."""
    d = depth_m.astype(np.float64).copy()
    valid = np.isfinite(d) & (d > 0)
    sigma = 0.001 + 0.002 * d**2
    d = d + rng.normal(size=d.shape) * sigma
    d = np.round(d * 1000.0) / 1000.0
    gy, gx = np.gradient(np.where(valid, depth_m, 0.0))
    edge = np.hypot(gx, gy) > 0.01
    drop = (edge & (rng.random(d.shape) < 0.5)) | (rng.random(d.shape) < 0.003) | ~valid
    d[drop] = 0.0
    return d.astype(np.float32)
