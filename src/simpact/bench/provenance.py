"""What produced a result: simpact's version and git revision, Python and the libraries that decide outcomes."""

from __future__ import annotations

import platform
import subprocess
from importlib import metadata
from pathlib import Path
from typing import Any

_LIBRARIES = ("numpy", "scipy", "mujoco", "warp-lang", "trimesh", "pydantic")


def git_revision(path: str | Path | None = None) -> dict[str, Any]:
    """``{"revision": sha, "dirty": bool}`` of the checkout holding ``path`` (default: this package); Nones
    outside a git checkout (an installed wheel)."""
    where = Path(path) if path is not None else Path(__file__).resolve().parent
    try:
        rev = subprocess.run(
            ["git", "-C", str(where), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10, check=True
        ).stdout.strip()
        status = subprocess.run(
            ["git", "-C", str(where), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout
    except (OSError, subprocess.SubprocessError):
        return {"revision": None, "dirty": None}
    return {"revision": rev or None, "dirty": bool(status.strip())}


def provenance() -> dict[str, Any]:
    """Package version, git revision (and whether the tree had uncommitted changes), Python, platform and the
    versions of the libraries that decide a trial's outcome."""
    from simpact._version import __version__

    libs: dict[str, str | None] = {}
    for name in _LIBRARIES:
        try:
            libs[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            libs[name] = None
    return {
        "simpact": __version__,
        "git": git_revision(),
        "python": platform.python_version(),
        "platform": platform.platform(terse=True),
        "libraries": libs,
    }
