"""simpact: robot manipulation planning with a VLM and physics simulation in the loop.

``import simpact`` stays light: no optional dependency (Warp, SDKs, Ray) is imported here.
"""

from simpact.core.observation import Observation
from simpact.core.scene import SceneSpec
from simpact.core.types import CameraIntrinsics, CameraSpec, GripperState, Pose, Waypoint, WorkspaceLimits
from simpact.errors import SimpactError

__version__ = "0.1.0"


def plan(observation, vlm=None, config=None, *, scene=None, run_dir=None, progress=None):
    """Plan from one observation (Algorithm 1). See :func:`simpact.planning.plan`."""
    from simpact.planning import plan as _plan

    return _plan(observation, vlm=vlm, config=config, scene=scene, run_dir=run_dir, progress=progress)


__all__ = [
    "CameraIntrinsics", "CameraSpec", "GripperState", "Observation", "Pose", "SceneSpec", "SimpactError",
    "Waypoint", "WorkspaceLimits", "plan",
]
