"""Choose MuJoCo's offscreen GL backend before ``mujoco`` is first imported.

MuJoCo reads ``MUJOCO_GL`` once, at import. We prefer EGL, fall back to OSMesa, and respect a value the
user already set. Every simpact module imports mujoco through here.
"""

from __future__ import annotations

import ctypes.util
import os


def _probe() -> str:
    if ctypes.util.find_library("EGL"):
        return "egl"
    if ctypes.util.find_library("OSMesa"):
        return "osmesa"
    return "egl"  # rendering will fail with a RenderError naming the packages


if not os.environ.get("MUJOCO_GL"):
    os.environ["MUJOCO_GL"] = _probe()
if os.environ["MUJOCO_GL"] == "osmesa":
    os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")

import mujoco  # noqa: E402

GL_BACKEND = os.environ["MUJOCO_GL"]


def _rebind_if_imported_earlier() -> None:
    """If mujoco was imported before simpact without MUJOCO_GL, it bound GLFW, which fails without a display.
    Rebind its offscreen context class to the headless backend chosen above."""
    try:
        from mujoco.rendering.classic import gl_context
    except ImportError:  # older mujoco: the context module is chosen lazily
        return
    current = getattr(gl_context, "GLContext", None)
    if current is None or "glfw" not in getattr(current, "__module__", "") or os.environ.get("DISPLAY"):
        return
    try:
        if GL_BACKEND == "egl":
            from mujoco.egl import GLContext
        elif GL_BACKEND == "osmesa":
            from mujoco.osmesa import GLContext
        else:
            return
    except ImportError:
        return
    gl_context.GLContext = GLContext


_rebind_if_imported_earlier()
DEBIAN_GL_PACKAGES = "libegl1 libegl-mesa0 libgl1-mesa-dri (EGL) or libosmesa6 (OSMesa)"

__all__ = ["DEBIAN_GL_PACKAGES", "GL_BACKEND", "mujoco"]
