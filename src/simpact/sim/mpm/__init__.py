"""Explicit MLS-MPM for dough, jelly, foam, metal and granular matter (``simpact[mpm]`` for the Warp solver).

Importing this package does not import Warp; building an ``MPMSimulator`` with ``backend="warp"`` does, and
raises ``MissingDependencyError`` naming ``pip install 'simpact[mpm]'`` when it is absent.
"""

from simpact.sim.mpm.config import MPMConfig
from simpact.sim.mpm.scenes import (
    block_particles,
    dough_scene,
    dough_squeeze_plan,
    sweep_plan,
    sweeping_scene,
)
from simpact.sim.mpm.simulator import MPMSimulator, MPMState, with_particles

__all__ = [
    "MPMConfig",
    "MPMSimulator",
    "MPMState",
    "block_particles",
    "dough_scene",
    "dough_squeeze_plan",
    "sweep_plan",
    "sweeping_scene",
    "with_particles",
]
