"""franky-sim (PyPI, Apache-2.0) for testing the Franka world without a robot: a simulated FR3 (MuJoCo) that
speaks the libfranka network protocol on a loopback address, so the real franky client connects to it.

It runs as its own process from its own venv under ``$SIMPACT_VENVS`` (default ``~/.cache/simpact/venvs``), like
the benchmark worlds (``simpact.worlds.bridge.venvs``): it pulls Pinocchio and its C++ libraries, which simpact
itself does not need. ``install()`` builds that venv (``pip install franky-sim``); :class:`FrankySim` starts
the server (``servers/franky_sim_server.py``), optionally with free bodies on its floor (boxes, cylinders,
spheres: a lab task's objects), and stops it.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from simpact.errors import ConfigError, MissingDependencyError
from simpact.worlds.bridge import venvs

PACKAGES = ("franky-sim==1.0.4",)
SERVER = Path(__file__).parent / "servers" / "franky_sim_server.py"
INSTALL_HINT = (f"{sys.executable} -c 'from simpact.robot import frankysim; frankysim.install()'  "
                "(python -m venv ~/.cache/simpact/venvs/franky-sim && ~/.cache/simpact/venvs/franky-sim/bin/pip "
                "install franky-sim==1.0.4)")


def python() -> Path:
    return venvs.root() / "franky-sim" / "bin" / "python"


def installed() -> bool:
    exe = python()
    return exe.exists() and subprocess.run([str(exe), "-c", "import franky_sim"], capture_output=True).returncode == 0


def install(quiet: bool = True) -> Path:
    """Create the franky-sim venv and install franky-sim into it (needs the package index once)."""
    exe = python()
    if not exe.exists():
        exe.parent.parent.parent.mkdir(parents=True, exist_ok=True)
        subprocess.run([sys.executable, "-m", "venv", str(exe.parent.parent)], check=True)
    r = subprocess.run([str(exe), "-m", "pip", "install", *(["-q"] if quiet else []), *PACKAGES],
                       capture_output=quiet, text=True)
    if r.returncode != 0:
        raise ConfigError(f"installing franky-sim failed:\n{(r.stderr or '')[-2000:]}")
    return exe


class FrankySim:
    """A running franky-sim server: ``host`` to connect franky to, ``bodies()`` the boxes' poses."""

    def __init__(self, host: str = "127.0.0.1", boxes: tuple[str, ...] = (), bodies: list[dict] | None = None,
                 floor_friction: float | None = None, timeout_s: float = 60.0):
        if not installed():
            raise MissingDependencyError(f"franky-sim is not installed; install it with: {INSTALL_HINT}")
        cmd = [str(python()), str(SERVER), "--host", host, *sum((["--box", b] for b in boxes), []),
               "--bodies", json.dumps(bodies or [])]
        if floor_friction is not None:
            cmd += ["--floor-friction", str(floor_friction)]
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True)
        line = self._line(timeout_s)
        if not line.get("ready"):
            self.close()
            raise ConfigError(f"franky-sim did not start: {line}")
        self.host, self.info = line["host"], line

    def _line(self, timeout_s: float = 30.0) -> dict:
        import select

        ready, _, _ = select.select([self.proc.stdout], [], [], timeout_s)
        out = self.proc.stdout.readline() if ready else ""
        if not out:
            err = self.proc.stderr.read() if self.proc.poll() is not None else "(no answer)"
            raise ConfigError(f"franky-sim server gave no answer: {err[-2000:]}")
        return json.loads(out)

    def bodies(self) -> dict:
        self.proc.stdin.write(json.dumps({"cmd": "bodies"}) + "\n")
        self.proc.stdin.flush()
        return self._line()["bodies"]

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.proc.stdin.write(json.dumps({"cmd": "quit"}) + "\n")
                self.proc.stdin.flush()
                self.proc.wait(timeout=10)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait()

    def __enter__(self) -> FrankySim:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
