"""Helpers shared by the network backends: API keys from the environment, local-server detection."""

from __future__ import annotations

import os
import threading
from collections import OrderedDict
from concurrent.futures import ThreadPoolExecutor
from urllib.parse import urlparse

from simpact.errors import ConfigError

# Every environment variable any backend reads a secret from; simpact.vlm.policy redacts their values.
KEY_ENV_VARS = ("GEMINI_API_KEY", "GOOGLE_API_KEY", "OPENAI_API_KEY", "ANTHROPIC_API_KEY")
LOCAL_PLACEHOLDER_KEY = "not-needed"


def api_key(env_vars: tuple[str, ...], backend: str, *, optional: bool = False) -> str | None:
    """The first non-empty value among ``env_vars``; a ConfigError naming them if none is set."""
    for var in env_vars:
        v = os.environ.get(var, "").strip()
        if v:
            return v
    if optional:
        return None
    names = " or ".join(env_vars)
    raise ConfigError(
        f"the '{backend}' VLM backend needs an API key: set the environment variable {names} "
        f"(keys are read only from the environment), or use --vlm offline / --vlm manual"
    )


def is_local_url(url: str | None) -> bool:
    """True for loopback or private-network hosts (vLLM, Ollama, llama.cpp servers usually need no key)."""
    if not url:
        return False
    host = (urlparse(url).hostname or "").lower()
    return (
        host in ("localhost", "127.0.0.1", "::1", "0.0.0.0")
        or host.endswith(".local")
        or host.startswith(("10.", "192.168.", "127."))
        or any(host.startswith(f"172.{i}.") for i in range(16, 32))
    )


def secret_values() -> list[str]:
    """Current values of the key variables (for redaction), longest first."""
    vals = {os.environ.get(v, "").strip() for v in KEY_ENV_VARS}
    return sorted((v for v in vals if len(v) >= 4), key=len, reverse=True)


def redact(text: str) -> str:
    """``text`` with every API key value from the environment replaced by ``***``."""
    for v in secret_values():
        text = text.replace(v, "***")
    return text


_PNG_MEMO: OrderedDict[tuple[int, int], tuple[object, bytes]] = OrderedDict()  # (id, max side) -> (image, PNG)
_PNG_MEMO_SIZE = 128  # one optimizer request of K_max = 13 rollouts carries about 52
_png_lock = threading.Lock()
_png_pool: ThreadPoolExecutor | None = None


def _png(img, max_side_px: int) -> bytes:
    """PNG bytes of ``img`` downscaled to ``max_side_px``, memoized by the image object: the optimizer's requests
    resend every earlier screenshot, and encoding is the slow part of building them (request images are never
    modified in place)."""
    from simpact.vlm.images import png_bytes

    key = (id(img), max_side_px)
    with _png_lock:
        hit = _PNG_MEMO.get(key)
        if hit is not None and hit[0] is img:
            _PNG_MEMO.move_to_end(key)
            return hit[1]
    data = png_bytes(img, max_side_px)
    with _png_lock:
        _PNG_MEMO[key] = (img, data)  # the reference keeps the id from being reused while memoized
        while len(_PNG_MEMO) > _PNG_MEMO_SIZE:
            _PNG_MEMO.popitem(last=False)
    return data


def image_parts(request, max_side_px: int) -> list[tuple[str, bytes]]:
    """``(name, PNG bytes)`` for each request image, downscaled to ``max_side_px``; unnamed ones get fig_i.png."""
    names = list(request.image_names) + [f"fig_{i}.png" for i in range(len(request.image_names), len(request.images))]
    images = list(request.images)
    if len(images) > 1:
        # Pillow's zlib releases the GIL: the first optimizer request encodes about 40 screenshots, on the
        # planner's critical path
        global _png_pool
        with _png_lock:
            if _png_pool is None:
                _png_pool = ThreadPoolExecutor(max(1, min(4, os.cpu_count() or 1)), thread_name_prefix="simpact-png")
        data = list(_png_pool.map(lambda img: _png(img, max_side_px), images))
    else:
        data = [_png(img, max_side_px) for img in images]
    return [(names[i], d) for i, d in enumerate(data)]


def describe(backend) -> str:
    """The repr of a network backend: name, model and base URL, never a key."""
    url = getattr(backend.options, "base_url", None)
    return f"{type(backend).__name__}(model={backend.model!r}" + (f", base_url={url!r})" if url else ")")
