"""Probing of optional heavy dependencies, imported only inside the functions that need them."""

from __future__ import annotations

import importlib
import importlib.util
from types import ModuleType

from simpact.errors import MissingDependencyError

# module name -> extra that provides it
_EXTRAS = {
    "warp": "mpm",
    "google.genai": "gemini",
    "openai": "openai",
    "anthropic": "anthropic",
    "ray": "ray",
    "coacd": "geometry",
    "manifold3d": "geometry",
    "imageio": "video",
    "torch": "foundation",
    "transformers": "foundation",
    "sam2": "foundation",
    "sam2.build_sam": "foundation",
    "sam2.sam2_image_predictor": "foundation",
    "franky": "franka",
    "pyrealsense2": "realsense",
    "cv2": "calibration",
}
# What else a module needs beyond its extra.
_NOTES = {"pyrealsense2": " (on Debian it also needs libusb-1.0-0: apt-get install libusb-1.0-0)"}


def require(module: str, purpose: str = "") -> ModuleType:
    """Import ``module`` or raise an error that names the ``pip install 'simpact[extra]'`` fix."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        extra = _EXTRAS.get(module, module.split(".")[0])
        why = f" for {purpose}" if purpose else ""
        raise MissingDependencyError(
            f"'{module}' is needed{why} but cannot be imported ({exc}). Install it with: "
            f"pip install 'simpact[{extra}]'{_NOTES.get(module, '')}"
        ) from exc
