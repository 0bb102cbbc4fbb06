"""The benchmarks' own virtual environments: where they live, what each pins, and the one command that builds them.

A benchmark whose pins conflict with simpact's (Meta-World wants MuJoCo 3.3; ManiSkill wants torch and SAPIEN)
runs in a venv of its own under ``$SIMPACT_VENVS`` (default ``~/.cache/simpact/venvs``)::

    simpact worlds install metaworld      # python -m venv + pip install metaworld==3.1.1 packaging
    simpact worlds install maniskill      # torch (CPU) + mani-skill 3.0.1; rendering needs a CPU Vulkan driver

The venv needs nothing from simpact: the bridge server is a single file run by path with the venv's python.
"""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

from simpact.errors import ConfigError, MissingDependencyError


@dataclass(frozen=True)
class BenchmarkEnv:
    name: str
    packages: tuple[str, ...]
    server: str  # file name in simpact/worlds/bridge/servers/
    import_check: str  # a module whose import proves the install
    note: str = ""


ENVS: dict[str, BenchmarkEnv] = {
    "metaworld": BenchmarkEnv("metaworld", ("metaworld==3.1.1", "packaging"), "metaworld_server.py", "metaworld"),
    "maniskill": BenchmarkEnv(
        "maniskill", ("torch==2.13.0", "mani-skill==3.0.1"), "maniskill_server.py", "mani_skill",
        note="rendering needs a CPU Vulkan driver: run ../shared/tools/install_lavapipe.sh DIR and set "
             "SIMPACT_VULKAN_ENV=DIR/env.sh (see docs/worlds.md)"),
}


def root() -> Path:
    return Path(os.environ.get("SIMPACT_VENVS", Path.home() / ".cache" / "simpact" / "venvs")).expanduser()


def env(name: str) -> BenchmarkEnv:
    if name not in ENVS:
        raise ConfigError(f"no benchmark environment {name!r}; known: {', '.join(sorted(ENVS))}")
    return ENVS[name]


def python(name: str) -> Path:
    """The venv's interpreter, or a MissingDependencyError naming the install command."""
    spec = env(name)
    exe = root() / spec.name / "bin" / "python"
    if not exe.exists():
        raise MissingDependencyError(f"the {name} benchmark is not installed (no {exe}); install it with: "
                                     f"simpact worlds install {name}")
    return exe


def server_path(name: str) -> Path:
    return Path(__file__).parent / "servers" / env(name).server


def install(name: str, *, quiet: bool = True) -> Path:
    """Create the venv and pip-install the benchmark's pins into it; returns its python. Idempotent."""
    spec = env(name)
    d = root() / spec.name
    exe = d / "bin" / "python"
    if not exe.exists():
        d.parent.mkdir(parents=True, exist_ok=True)
        subprocess.run([sys.executable, "-m", "venv", str(d)], check=True)
    cmd = [str(exe), "-m", "pip", "install", *(["-q"] if quiet else []), *spec.packages]
    r = subprocess.run(cmd, capture_output=quiet, text=True)
    if r.returncode != 0:
        raise ConfigError(f"installing {name} failed ({' '.join(cmd)}):\n{(r.stderr or '')[-2000:]}")
    check = subprocess.run([str(exe), "-c", f"import {spec.import_check}"], capture_output=True, text=True)
    if check.returncode != 0:
        raise ConfigError(f"{name} installed but `import {spec.import_check}` fails:\n{check.stderr[-2000:]}")
    return exe


def installed(name: str) -> bool:
    return (root() / env(name).name / "bin" / "python").exists()
