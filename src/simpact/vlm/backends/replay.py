"""The ``replay`` backend: answers from a recorded transcript; ``RecordingBackend`` writes one.

Transcript format (JSON Lines, UTF-8), one exchange per line::

    {"key": "<sha256>", "role": "sample", "model": "gemini-3.8-flash", "text": "<reply text>",
     "request": {"system": "...", "text": "...", "images": {"fig_0.png": "<sha256>"}, "schema": "<sha256>",
                 "repeat": 0}}

``key`` is ``simpact.vlm.cache.request_key(request)`` with an empty backend name and model, so a transcript
recorded from any backend replays under any other. ``request`` keeps the prompt text and the images' digests so
that a request the transcript does not hold can be explained: the closest recorded request of its role, the
first lines where their prompts differ, or that only an image differs (transcripts recorded before it was kept
still replay, with a shorter explanation). Repeated keys answer in recorded order (a repeated request may have
had different answers); past the last one ``ReplayBackend`` raises unless ``repeat_last=True``.
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import json
import os
import threading
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from simpact.errors import ConfigError, ReplayMismatch
from simpact.vlm.cache import request_key
from simpact.vlm.protocol import VLMBackend, VLMReply, VLMRequest
from simpact.vlm.schemas import schema_json

RERECORD_HINT = (
    "re-record the transcript: run the same command with `--vlm manual --record TRANSCRIPT` and answer the "
    'changed requests (docs/vlm.md, "Hand-answered runs")'
)


def _digest(b: bytes) -> str:
    return hashlib.sha256(b).hexdigest()


def request_record(request: VLMRequest) -> dict[str, Any]:
    """What a transcript keeps of a request to explain a later mismatch: the prompt text, image and schema digests."""
    names = list(request.image_names) or [f"image_{i}" for i in range(len(request.images))]
    images = {}
    for name, img in zip(names, request.images, strict=False):
        a = np.ascontiguousarray(img)
        images[name] = _digest(f"{a.shape}{a.dtype}".encode() + a.tobytes())
    return {
        "system": request.system,
        "text": request.text,
        "images": images,
        "schema": _digest(schema_json(request.schema).encode()),
        "repeat": request.repeat,
    }


def explain_mismatch(
    request: VLMRequest, recorded: list[tuple[int, dict[str, Any]]], path: Path, hint: str = RERECORD_HINT
) -> str:
    """Why ``request`` is not in the transcript at ``path``: the closest recorded request of its role
    (``recorded`` holds ``(line number, record)`` pairs) and how the two differ."""
    head = f"replay: a {request.role!r} request is not in the transcript {path}"
    same_role = [(n, r) for n, r in recorded if r.get("role") == request.role]
    if not same_role:
        roles = sorted({str(r.get("role")) for _, r in recorded})
        return f"{head}: it holds no {request.role!r} request at all (roles recorded: {', '.join(roles)}); {hint}"
    with_prompts = [(n, r) for n, r in same_role if isinstance(r.get("request"), dict)]
    if not with_prompts:
        return (
            f"{head}: none of its {len(same_role)} {request.role!r} requests match, and it was recorded before "
            f"transcripts kept the prompt, so the difference cannot be shown; {hint}"
        )
    now = request_record(request)
    new_lines = (now["system"] + "\n\n" + now["text"]).splitlines()

    def closeness(item: tuple[int, dict[str, Any]]) -> float:
        rec = item[1]["request"]
        old = (str(rec.get("system", "")) + "\n\n" + str(rec.get("text", ""))).splitlines()
        return difflib.SequenceMatcher(None, old, new_lines, autojunk=False).ratio()

    n, rec = max(with_prompts, key=closeness)
    old_req = rec["request"]
    parts = [f"{head}. The closest recorded {request.role!r} request is at line {n}"]
    for field in ("system", "text"):
        old_lines, cur = str(old_req.get(field, "")).splitlines(), now[field].splitlines()
        if old_lines == cur:
            continue
        shown = 0
        for tag, i1, i2, j1, j2 in difflib.SequenceMatcher(None, old_lines, cur, autojunk=False).get_opcodes():
            if tag == "equal":
                continue
            was = " | ".join(_clip(s) for s in old_lines[i1 : min(i2, i1 + 2)]) or "(nothing)"
            now_s = " | ".join(_clip(s) for s in cur[j1 : min(j2, j1 + 2)]) or "(nothing)"
            parts.append(
                f"its {'system prompt' if field == 'system' else 'prompt'} differs at line {j1 + 1}: "
                f"recorded {was!r}, now {now_s!r}"
            )
            shown += 1
            if shown == 3:
                break
    texts_equal = old_req.get("system") == now["system"] and old_req.get("text") == now["text"]
    old_images, new_images = dict(old_req.get("images") or {}), now["images"]
    changed = sorted(k for k in set(old_images) | set(new_images) if old_images.get(k) != new_images.get(k))
    if texts_equal:
        what = []
        if changed:
            what.append(f"only images differ ({', '.join(changed)})")
        if old_req.get("schema") != now["schema"]:
            what.append("the reply schema differs")
        if old_req.get("repeat", 0) != now["repeat"]:
            what.append(f"it is repetition {now['repeat']}, the recorded one {old_req.get('repeat', 0)}")
        parts.append("the prompt texts are identical; " + ("; ".join(what) or "nothing recorded differs"))
    elif changed:
        parts.append(f"images differ too ({', '.join(changed)})")
    return ". ".join(parts) + f". To fix: {hint}"


def _clip(s: str, n: int = 160) -> str:
    return s if len(s) <= n else s[: n - 3] + "..."


class ReplayBackend:
    """Answers each request with the transcript's recorded reply; a request it does not hold, or one asked
    more often than it was recorded (unless ``repeat_last``), raises ``ReplayMismatch`` saying why."""

    name = "replay"

    def __init__(
        self, transcript: str | os.PathLike, *, model: str = "replay", repeat_last: bool = False, rerecord: str = ""
    ):
        self.path = Path(transcript)
        self.model = model or "replay"
        self.repeat_last = bool(repeat_last)
        self.hint = f"re-record it: {rerecord}" if rerecord else RERECORD_HINT
        if not self.path.is_file():
            raise ConfigError(f"no transcript at {self.path}; record one with --record FILE (RecordingBackend)")
        self._answers: dict[str, list[dict[str, Any]]] = defaultdict(list)
        self._recorded: list[tuple[int, dict[str, Any]]] = []
        for n, line in enumerate(self.path.read_text(encoding="utf-8").splitlines(), 1):
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
                self._answers[str(rec["key"])].append(rec)
                str(rec["text"])
            except (ValueError, KeyError, TypeError) as exc:
                raise ConfigError(
                    f'{self.path}:{n} is not a transcript line ({{"key": ..., "text": ...}} expected)'
                ) from exc
            self._recorded.append((n, rec))
        self._used: dict[str, int] = defaultdict(int)
        self._lock = threading.Lock()

    def __repr__(self) -> str:
        return f"ReplayBackend({str(self.path)!r}, {sum(map(len, self._answers.values()))} answers)"

    def complete(self, request: VLMRequest) -> VLMReply:
        key = request_key(request)
        with self._lock:
            recs = self._answers.get(key)
            if not recs:
                raise ReplayMismatch(explain_mismatch(request, self._recorded, self.path, self.hint))
            i = self._used[key]
            if i >= len(recs):
                if not self.repeat_last:
                    raise ReplayMismatch(
                        f"replay: the {request.role!r} request (key {key[:16]}...) was recorded {len(recs)} time(s) "
                        f"in {self.path} and is now asked a time more; the run asks more often than the recorded "
                        f"one did. Pass repeat_last=True (--vlm-option repeat_last=true) to answer it again with "
                        f"the last recorded reply, or {self.hint}"
                    )
                i = len(recs) - 1
            self._used[key] += 1
        rec = recs[i]
        return VLMReply(text=str(rec["text"]), model=str(rec.get("model") or self.model))


class ReusingBackend:
    """Answers the requests an earlier transcript holds with its replies, and asks ``inner`` for the others:
    re-recording a run after a change (docs/vlm.md, "Hand-answered runs"), where only the changed requests
    need a new answer."""

    def __init__(self, inner: VLMBackend, transcript: str | os.PathLike):
        self.inner, self.name, self.model = inner, inner.name, inner.model
        self.options = getattr(inner, "options", None)
        self.earlier = ReplayBackend(transcript, repeat_last=False)
        self.reused = 0
        self.asked = 0

    def __repr__(self) -> str:
        return f"ReusingBackend({self.inner!r}, {str(self.earlier.path)!r})"

    def complete(self, request: VLMRequest) -> VLMReply:
        try:
            reply = self.earlier.complete(request)
            self.reused += 1
            return dataclasses.replace(reply, model=reply.model if reply.model != "replay" else self.model)
        except ReplayMismatch:
            self.asked += 1
            return self.inner.complete(request)


class RecordingBackend:
    """Wrap ``inner`` and append every exchange, with what explains a later mismatch, to a transcript that
    ``ReplayBackend`` reads."""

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
        rec = {
            "key": request_key(request),
            "role": request.role,
            "model": reply.model,
            "text": reply.text,
            "request": request_record(request),
        }
        with self._lock, self.path.open("a", encoding="utf-8") as f:
            f.write(json.dumps(rec) + "\n")
        return reply
