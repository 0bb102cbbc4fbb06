"""The test command and the lock: a fresh machine installs exactly what CI tested, and the checks can fail."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from importlib import metadata
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def locked(path: Path) -> dict[str, str]:
    """``{normalized name: version}`` of a pip constraints file's ``name==version`` lines."""
    out = {}
    for line in path.read_text(encoding="utf-8").splitlines():
        m = re.match(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s;#]+)", line.strip())
        if m:
            out[re.sub(r"[-_.]+", "-", m.group(1)).lower()] = m.group(2)
    return out


def test_this_environment_has_exactly_the_locked_versions():
    """Every package constraints.txt pins is installed at its pinned version (install with -c constraints.txt)."""
    lock = Path(os.environ.get("SIMPACT_LOCK_FILE", ROOT / "constraints.txt"))
    pins = locked(lock)
    assert "mujoco" in pins and "numpy" in pins, f"{lock} pins neither mujoco nor numpy"
    wrong = []
    for name, want in sorted(pins.items()):
        try:
            have = metadata.version(name)
        except metadata.PackageNotFoundError:
            have = "not installed"
        if have != want:
            wrong.append(f"{name} {have} (locked {want})")
    assert not wrong, (
        f"this environment differs from {lock.name}: {', '.join(wrong)}; reinstall with "
        f"`.venv/bin/pip install -e '.[dev]' -c constraints.txt`, or re-lock (scripts/lock.py)"
    )


def test_the_test_command_fails_when_no_test_is_selected():
    """scripts/test.sh passes pytest's exit status through: a marker that selects nothing (exit 5) is a failure."""
    env = {**os.environ, "SIMPACT_TEST_NO_INSTALL": "1", "SIMPACT_VENV": sys.prefix}
    r = subprocess.run(
        [
            "bash",
            str(ROOT / "scripts" / "test.sh"),
            "-q",
            "-p",
            "no:cacheprovider",
            "-m",
            "no_such_marker_selects_nothing",
            "tests/test_lock_and_scripts.py",
        ],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 5, r.stdout[-2000:] + r.stderr[-2000:]
