"""The planner's projective-dynamics rope (the paper's solver for stiff deformables)."""

from simpact.sim.rope.config import RopeConfig
from simpact.sim.rope.contact import grasp_region
from simpact.sim.rope.model import RopeModel
from simpact.sim.rope.simulator import RopeSimulator, RopeState

__all__ = ["RopeConfig", "RopeModel", "RopeSimulator", "RopeState", "grasp_region"]
