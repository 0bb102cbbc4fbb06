"""franky-sim (PyPI, Apache-2.0) for testing the Franka world without a robot: a simulated FR3 (MuJoCo) that
speaks the libfranka network protocol on a loopback address, so the real franky client connects to it.

It runs as its own process from its own venv under ``$SIMPACT_VENVS`` (default ``~/.cache/simpact/venvs``), like
the benchmark worlds (``simpact.worlds.bridge.venvs``): it pulls Pinocchio and its C++ libraries, which simpact
itself does not need. ``simpact worlds install franky-sim`` builds that venv from its lock; :class:`FrankySim`
starts the server (``simpact/worlds/bridge/frankysim/server.py``, on the bridge's wire), optionally with free
bodies on its floor (boxes, cylinders, spheres: a lab task's objects), and stops it.
"""

from __future__ import annotations

import json
from pathlib import Path

from simpact.errors import MissingDependencyError
from simpact.worlds.bridge import venvs
from simpact.worlds.bridge.client import BridgeClient

INSTALL_HINT = "simpact worlds install franky-sim"


def python() -> Path:
    return venvs.root() / "franky-sim" / "bin" / "python"


def installed() -> bool:
    return venvs.installed("franky-sim")


def install(quiet: bool = True) -> Path:
    """Create the franky-sim venv and install its locked packages into it (needs the package index once)."""
    return venvs.install("franky-sim", quiet=quiet)


class FrankySim:
    """A running franky-sim server: ``host`` to connect franky to, ``bodies()`` the boxes' poses."""

    def __init__(
        self,
        host: str = "127.0.0.1",
        boxes: tuple[str, ...] = (),
        bodies: list[dict] | None = None,
        floor_friction: float | None = None,
        timeout_s: float = 60.0,
    ):
        if not installed():
            raise MissingDependencyError(f"franky-sim is not installed; install it with: {INSTALL_HINT}")
        args = ["--host", host, *sum((["--box", b] for b in boxes), []), "--bodies", json.dumps(bodies or [])]
        if floor_friction is not None:
            args += ["--floor-friction", str(floor_friction)]
        self.client = BridgeClient("franky-sim", args=args, timeout_s=timeout_s)
        self.info = self.client.info
        self.host = self.info["host"]

    def bodies(self) -> dict:
        return self.client.call("bodies")["bodies"]

    def close(self) -> None:
        self.client.close()

    def __enter__(self) -> FrankySim:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
