"""Image preparation for VLM requests: downscale to a longest side and encode as PNG."""

from __future__ import annotations

import io

import numpy as np

from simpact.errors import ConfigError


def as_rgb_uint8(image: np.ndarray) -> np.ndarray:
    """Check and return an (H, W, 3) uint8 array (an (H, W, 4) RGBA drops its alpha)."""
    a = np.asarray(image)
    if a.ndim != 3 or a.shape[2] not in (3, 4) or a.dtype != np.uint8:
        raise ConfigError(
            f"a VLM image must be an (H, W, 3) uint8 RGB array, got shape {a.shape} dtype {a.dtype}; "
            "convert with np.clip(img * 255, 0, 255).astype(np.uint8) for float images"
        )
    return a[:, :, :3]


def downscale(image: np.ndarray, max_side_px: int) -> np.ndarray:
    """Resize so that the longest side is at most ``max_side_px`` (aspect kept, Lanczos); never upscale."""
    from PIL import Image

    a = as_rgb_uint8(image)
    h, w = a.shape[:2]
    if max(h, w) <= max_side_px:
        return a
    s = max_side_px / max(h, w)
    size = (max(1, round(w * s)), max(1, round(h * s)))
    return np.asarray(Image.fromarray(a).resize(size, Image.Resampling.LANCZOS))


def png_bytes(image: np.ndarray, max_side_px: int | None = None) -> bytes:
    """PNG encoding of an (H, W, 3) uint8 image, downscaled first when ``max_side_px`` is given."""
    from PIL import Image

    a = downscale(image, max_side_px) if max_side_px else as_rgb_uint8(image)
    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(a)).save(buf, format="PNG")
    return buf.getvalue()
