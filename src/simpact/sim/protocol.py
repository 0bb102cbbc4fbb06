"""The simulator protocol every solver implements (MuJoCo rigid, projective-dynamics rope, MPM).

A simulator is built once from a ``SceneSpec``; ``initial_state()`` returns an opaque, picklable
state; ``rollout(state, waypoints)`` drives the gripper through the waypoints and returns a frozen
``Rollout`` with one ``Snapshot`` at the end of every waypoint. Divergence never raises: the rollout
comes back with ``ok=False``, the reason, and the snapshots up to the last good state.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol, runtime_checkable

import numpy as np

from simpact.core.types import Waypoint


@dataclass(frozen=True)
class RecordOptions:
    """What a rollout records besides snapshots."""

    screenshots: bool = True
    camera: str | None = None  # scene camera name; None = the first camera, or a default view
    width: int = 640
    height: int = 480
    trajectory: bool = False  # full state every ``trajectory_every`` steps
    trajectory_every: int = 10
    frames_every_s: float | None = None  # extra frames for an animation (GIF/MP4), None = none
    contact_pairs: tuple[tuple[str, str], ...] = ()  # named bodies whose contact to report ("*" = any)


@dataclass(frozen=True, eq=False)
class ObjectSnapshot:
    """One object's state: a rigid pose, or for deformables keypoints and the particle set's bounding box.

    ``position_m`` is the body origin (rigid) or the particle centroid (deformable); ``quat_wxyz`` is
    identity for deformables. ``keypoints_m`` are voxel-downsampled particle positions (M, 3).
    """

    kind: Literal["rigid", "deformable"]
    position_m: np.ndarray  # (3,)
    quat_wxyz: np.ndarray  # (4,)
    keypoints_m: np.ndarray | None = None  # (M, 3)
    bbox_min_m: np.ndarray | None = None  # (3,)
    bbox_max_m: np.ndarray | None = None  # (3,)
    particles_m: np.ndarray | None = None  # (N, 3), full set, not written to the context
    centerline_m: np.ndarray | None = None  # (K, 3) ordered along a rope, ends included (ropes only)

    def to_context(self) -> dict[str, Any]:
        d: dict[str, Any] = {"position": _r(self.position_m)}
        if self.kind == "rigid":
            d["orientation"] = _r(self.quat_wxyz)
        else:
            d["keypoints"] = [_r(k, 3) for k in (self.keypoints_m if self.keypoints_m is not None else [])]
            d["bbox"] = {"min": _r(self.bbox_min_m), "max": _r(self.bbox_max_m)}
            if self.centerline_m is not None:
                d["centerline"] = [_r(c, 3) for c in self.centerline_m]
        return d


@dataclass(frozen=True, eq=False)
class Snapshot:
    """State at the end of waypoint ``waypoint_index``: gripper TCP pose and width, every object."""

    waypoint_index: int
    time_s: float
    gripper_position_m: np.ndarray  # (3,)
    gripper_quat_wxyz: np.ndarray  # (4,)
    gripper_width_m: float
    objects: Mapping[str, ObjectSnapshot]
    screenshot: np.ndarray | None = None  # (H, W, 3) uint8

    def to_context(self, screenshot_name: str | None = None) -> dict[str, Any]:
        d: dict[str, Any] = {
            "waypoint_index": self.waypoint_index,
            "gripper": {
                "position": _r(self.gripper_position_m),
                "orientation": _r(self.gripper_quat_wxyz),
                "width": round(float(self.gripper_width_m), 4),
            },
            "objects": {name: o.to_context() for name, o in self.objects.items()},
        }
        if screenshot_name is not None:
            d["screenshot"] = screenshot_name
        return d


@dataclass(frozen=True, eq=False)
class Rollout:
    """The result of driving the gripper through ``waypoints`` from an initial state."""

    ok: bool
    waypoints: tuple[Waypoint, ...]
    snapshots: tuple[Snapshot, ...]
    initial: Snapshot
    failure: str | None = None  # why the rollout stopped early (divergence), None if it ran to the end
    final_state: Any = None  # the simulator's opaque state after the last good step
    contacts: Mapping[str, bool] = field(default_factory=dict)  # "a|b" -> did they touch at any time
    trajectory: np.ndarray | None = None  # (T, state_dim) when requested
    frames: tuple[np.ndarray, ...] = ()  # animation frames when requested
    sim_time_s: float = 0.0
    wall_time_s: float = 0.0
    solver: str = ""

    @property
    def final(self) -> Snapshot:
        return self.snapshots[-1] if self.snapshots else self.initial


@runtime_checkable
class Simulator(Protocol):
    """What the planner needs from a physics engine. Implementations must be picklable by scene spec."""

    name: str

    def initial_state(self) -> Any:
        """The state at rest as built from the scene (picklable)."""
        ...

    def rollout(self, state: Any, waypoints: Sequence[Waypoint], record: RecordOptions = RecordOptions()) -> Rollout:
        """Drive the gripper through ``waypoints`` from ``state``; never raises on divergence."""
        ...

    def close(self) -> None:
        """Release renderers and other resources."""
        ...


def _r(v, nd: int = 4) -> list[float]:
    return [round(float(x), nd) for x in np.asarray(v).ravel()]


def voxel_downsample(points_m: np.ndarray, voxel_m: float) -> np.ndarray:
    """Centroids of the occupied voxels of size ``voxel_m`` (M, 3), ordered by voxel index."""
    P = np.asarray(points_m, float)
    if len(P) == 0:
        return P.reshape(0, 3)
    keys = np.floor(P / voxel_m).astype(np.int64)
    _, inv, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    sums = np.zeros((len(counts), 3))
    np.add.at(sums, inv.ravel(), P)
    return sums / counts[:, None]


def deformable_snapshot(
    particles_m: np.ndarray,
    voxel_m: float = 0.02,
    keep_particles: bool = True,
    ordered: bool = False,
    centerline_points: int = 20,
) -> ObjectSnapshot:
    """The paper's deformable state: centroid, voxel-downsampled keypoints and the bounding box. For an
    ``ordered`` body (a rope's particles run from one end to the other) also an ordered centreline."""
    P = np.asarray(particles_m, float)
    centerline = None
    if ordered:
        idx = np.unique(np.round(np.linspace(0, len(P) - 1, min(centerline_points, len(P)))).astype(int))
        centerline = P[idx].copy()
    return ObjectSnapshot(
        kind="deformable",
        position_m=P.mean(axis=0),
        quat_wxyz=np.array([1.0, 0.0, 0.0, 0.0]),
        keypoints_m=voxel_downsample(P, voxel_m),
        bbox_min_m=P.min(axis=0),
        bbox_max_m=P.max(axis=0),
        particles_m=P.copy() if keep_particles else None,
        centerline_m=centerline,
    )
