"""Pick the simulator a scene needs: MPM if it has MPM bodies, the rope solver for PD bodies, else MuJoCo."""

from __future__ import annotations

from simpact.core.scene import SceneSpec
from simpact.sim.protocol import Simulator


def simulator_kind(scene: SceneSpec) -> str:
    kinds = {d.solver for d in scene.deformables}
    if "mpm" in kinds:
        return "mpm"
    if "pd" in kinds:
        return "rope"
    return "mujoco"


def make_simulator(scene: SceneSpec, config=None) -> Simulator:
    """A fresh simulator for ``scene``; ``config`` is that simulator's config model (None = defaults)."""
    kind = simulator_kind(scene)
    if kind == "mpm":
        from simpact.sim.mpm import MPMConfig, MPMSimulator

        return MPMSimulator(scene, config or MPMConfig())
    if kind == "rope":
        from simpact.sim.rope import RopeConfig, RopeSimulator

        return RopeSimulator(scene, config or RopeConfig())
    from simpact.sim.mujoco import MujocoSimulator, RigidSimConfig

    return MujocoSimulator(scene, config or RigidSimConfig())
