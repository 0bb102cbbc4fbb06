"""The robot extras' imports, each with the install command in its error (simpact._optional covers the rest)."""

from __future__ import annotations

import importlib
from types import ModuleType

from simpact.errors import MissingDependencyError

# module -> (extra, what else may be needed)
_EXTRAS = {
    "franky": ("franka", ""),
    "pyrealsense2": ("realsense", " (on Debian it also needs libusb-1.0-0: apt-get install libusb-1.0-0)"),
    "cv2": ("calibration", ""),
}


def need(module: str, purpose: str) -> ModuleType:
    """Import ``module`` or raise MissingDependencyError with ``pip install 'simpact[EXTRA]'``."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        extra, more = _EXTRAS[module]
        raise MissingDependencyError(
            f"'{module}' is needed for {purpose} but cannot be imported ({exc}). Install it "
            f"with: pip install 'simpact[{extra}]'{more}"
        ) from exc
