"""simpact: robot manipulation planning with a VLM and physics simulation in the loop.

``import simpact`` stays light: no optional dependency (Warp, SDKs, Ray) is imported here, and ``simpact.plan``
(:func:`simpact.planning.plan`, the planner itself with its whole signature) is imported on first use.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from simpact._version import __version__
from simpact.core.observation import Observation
from simpact.core.scene import SceneSpec
from simpact.core.types import CameraIntrinsics, CameraSpec, GripperState, Pose, Waypoint, WorkspaceLimits
from simpact.errors import SimpactError

if TYPE_CHECKING:
    from simpact.planning.planner import plan


def __getattr__(name: str) -> Any:
    if name == "plan":
        from simpact.planning.planner import plan

        return plan
    raise AttributeError(f"module 'simpact' has no attribute {name!r}")


__all__ = [
    "CameraIntrinsics",
    "CameraSpec",
    "GripperState",
    "Observation",
    "Pose",
    "SceneSpec",
    "SimpactError",
    "Waypoint",
    "WorkspaceLimits",
    "__version__",
    "plan",
]
