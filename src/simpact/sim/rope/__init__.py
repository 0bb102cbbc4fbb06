"""The planner's projective-dynamics rope (the paper's solver for stiff deformables)."""

from simpact.sim.rope.model import RopeModel
from simpact.sim.rope.simulator import RopeConfig, RopeSimulator, RopeState, grasp_region

__all__ = ["RopeConfig", "RopeModel", "RopeSimulator", "RopeState", "grasp_region"]
