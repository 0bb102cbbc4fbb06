"""Simulators behind one protocol: MuJoCo rigid bodies, projective-dynamics rope, MPM (``simpact[mpm]``)."""

from simpact.sim.protocol import ObjectSnapshot, RecordOptions, Rollout, Simulator, Snapshot

__all__ = ["ObjectSnapshot", "RecordOptions", "Rollout", "Simulator", "Snapshot"]
