"""The ``replay`` backend: answers from a recorded transcript; ``RecordingBackend`` writes one.

Transcript format (JSON Lines, UTF-8), one exchange per line:
    {"key": "<sha256>", "role": "sample", "model": "gemini-3.8-flash", "text": "<reply text>"}
``key`` is ``simpact.vlm.cache.request_key(request)`` with an empty backend name and model, so a transcript
recorded from any backend replays under any other. Repeated keys answer in recorded order (a repeated request,
e.g. at temperature > 0, may have had different answers); past the last one the last answer repeats.
A request not in the transcript is a ``VLMError`` naming its key and role.
"""

from __future__ import annotations

import json
import os
import threading
from collections import defaultdict
from pathlib import Path
from typing import Any

from simpact.errors import ConfigError, VLMError
from simpact.vlm.cache import request_key
from simpact.vlm.protocol import VLMBackend, VLMReply, VLMRequest


class ReplayBackend:
    name = "replay"

    def __init__(self, transcript: str | os.PathLike, *, model: str = "replay"):
        self.path = Path(transcript)
        self.model = model or "replay"
        if not self.path.is_file():
            raise ConfigError(f"no transcript at {self.path}; record one with RecordingBackend(inner, path)")
        self._answers: dict[str, list[dict[str, Any]]] = defaultdict(list)
        for n, line in enumerate(self.path.read_text(encoding="utf-8").splitlines(), 1):
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
                self._answers[str(rec["key"])].append(rec)
                str(rec["text"])
            except (ValueError, KeyError, TypeError) as exc:
                raise ConfigError(f"{self.path}:{n} is not a transcript line "
                                  '({"key": ..., "text": ...} expected)') from exc
        self._used: dict[str, int] = defaultdict(int)
        self._lock = threading.Lock()

    def __repr__(self) -> str:
        return f"ReplayBackend({str(self.path)!r}, {sum(map(len, self._answers.values()))} answers)"

    def complete(self, request: VLMRequest) -> VLMReply:
        key = request_key(request)
        with self._lock:
            recs = self._answers.get(key)
            if not recs:
                raise VLMError(f"request (role {request.role!r}, key {key[:16]}...) is not in the transcript "
                               f"{self.path}; the prompt, images or schema differ from the recorded run")
            i = min(self._used[key], len(recs) - 1)
            self._used[key] += 1
        rec = recs[i]
        return VLMReply(text=str(rec["text"]), model=str(rec.get("model") or self.model))


class RecordingBackend:
    """Wrap ``inner`` and append every exchange to a transcript that ``ReplayBackend`` reads."""

    def __init__(self, inner: VLMBackend, transcript: str | os.PathLike):
        self.inner = inner
        self.name = inner.name
        self.model = inner.model
        self.options = getattr(inner, "options", None)
        self.path = Path(transcript)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._lock = threading.Lock()

    def __repr__(self) -> str:
        return f"RecordingBackend({self.inner!r}, {str(self.path)!r})"

    def complete(self, request: VLMRequest) -> VLMReply:
        reply = self.inner.complete(request)
        rec = {"key": request_key(request), "role": request.role, "model": reply.model, "text": reply.text}
        with self._lock, self.path.open("a", encoding="utf-8") as f:
            f.write(json.dumps(rec) + "\n")
        return reply
