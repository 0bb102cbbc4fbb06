"""Request hashing and the response cache.

``request_key`` is the sha256 of (backend name, model, system, text, every image's shape and bytes, the strict
schema JSON, and ``repeat`` when it is not 0); ``role``, ``context`` and sampling settings are not part of it.
``CachedBackend`` stores one JSON file per key, ``CACHE_DIR/ab/abcdef....json``, holding the reply text and
model (never a key or a header); a hit returns the stored text with zero tokens and zero latency, without
calling the inner backend.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from simpact.core.io import atomic_write
from simpact.vlm.protocol import VLMBackend, VLMReply, VLMRequest
from simpact.vlm.schemas import schema_json


def request_key(request: VLMRequest, backend: str = "", model: str = "") -> str:
    """Hex sha256 identifying ``request`` as sent to ``backend:model``."""
    h = hashlib.sha256()

    def field(b: bytes) -> None:  # length-prefixed so that field boundaries cannot collide
        h.update(len(b).to_bytes(8, "little"))
        h.update(b)

    for s in (backend, model, request.system, request.text, schema_json(request.schema)):
        field(s.encode("utf-8"))
    for img in request.images:
        a = np.ascontiguousarray(img)
        field(f"{a.shape}{a.dtype}".encode())
        field(a.tobytes())
    if request.repeat:  # repetition 0 keeps the key it had before repetitions were keyed
        field(f"repeat={request.repeat}".encode())
    return h.hexdigest()


class CachedBackend:
    """Wrap ``inner`` with an on-disk cache keyed by :func:`request_key` (with the inner name and model)."""

    def __init__(self, inner: VLMBackend, cache_dir: str | os.PathLike):
        self.inner = inner
        self.name = inner.name
        self.model = inner.model
        self.options = getattr(inner, "options", None)  # so the policy reads the inner max_retries
        self.cache_dir = Path(cache_dir)
        self.hits = 0
        self.misses = 0

    def __repr__(self) -> str:
        return f"CachedBackend({self.inner!r}, cache_dir={str(self.cache_dir)!r})"

    def path_for(self, request: VLMRequest) -> Path:
        key = request_key(request, self.inner.name, self.inner.model)
        return self.cache_dir / key[:2] / f"{key}.json"

    def complete(self, request: VLMRequest) -> VLMReply:
        path = self.path_for(request)
        if path.is_file():
            try:
                rec: dict[str, Any] = json.loads(path.read_text(encoding="utf-8"))
                self.hits += 1
                return VLMReply(text=str(rec["text"]), model=str(rec.get("model", self.model)))
            except (OSError, ValueError, KeyError):
                pass  # a corrupt entry is a miss and gets overwritten
        self.misses += 1
        reply = self.inner.complete(request)
        rec = {
            "text": reply.text,
            "model": reply.model,
            "role": request.role,
            "input_tokens": reply.input_tokens,
            "output_tokens": reply.output_tokens,
        }
        atomic_write(path, json.dumps(rec))
        return reply
