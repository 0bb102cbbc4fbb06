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
}


def require(module: str, purpose: str = "") -> ModuleType:
    """Import ``module`` or raise an error that names the ``pip install 'simpact[extra]'`` fix."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        extra = _EXTRAS.get(module, module.split(".")[0])
        why = f" for {purpose}" if purpose else ""
        raise MissingDependencyError(
            f"'{module}' is needed{why} but is not installed. Install it with: pip install 'simpact[{extra}]'"
        ) from exc
