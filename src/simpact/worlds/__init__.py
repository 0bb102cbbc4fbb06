"""Worlds: what simpact plans for. The protocol (``World``, ``Execution``, ``Verdict``), the registry of world
kinds (entry-point group ``simpact.worlds``), and ``MovedFrame``, which shows any world in a moved frame."""

from simpact.worlds.protocol import Execution, Verdict, World, world_verdict
from simpact.worlds.registry import make, names, register

__all__ = ["Execution", "Verdict", "World", "make", "names", "register", "world_verdict"]
