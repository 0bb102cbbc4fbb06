"""MuJoCo rigid-body simulation: model building with MjSpec, rollouts and offscreen rendering."""

from simpact.sim.mujoco.simulator import MujocoSimulator, RigidSimConfig

__all__ = ["MujocoSimulator", "RigidSimConfig"]
