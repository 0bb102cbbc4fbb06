"""What perception learned that holds for the whole task: which objects the instruction involves (Q1) and each
object's physical parameters (Q2-Q5).

After execution the outcome is perceived again from a new image, and a replan starts from that scene: the
objects and their materials are the same, so those answers are reused instead of asked again. Only an object
perception had not asked about before (a new name, a member the segmentation finds only now) reaches the VLM,
so judging a rigid task's real outcome costs one call, the judge's. ``PerceptionMemory.wrap(backend)`` is the
backend perception is given; it answers a request from memory when its *question* was answered before, whatever
the image:

    objects (Q1)   keyed by the instruction
    physics        keyed by the question (Q2-Q5), the object's name and its kind

Everything else passes through. Only answers that validate against the request's schema are remembered. The
memory of a run directory is ``scene/answers.json`` (so a resumed demo remembers too).

It also keeps each rigid object as first perceived (``known``: ``perception.remembered.KnownObject``, its size,
position and colour before any action; ``scene/known_objects.json``), which perceiving an outcome uses to tell a
stacked object from its support: a rigid object's size after a stack is its own.

Identification (``simpact.planning.identify``, opt-in) adds parameters fitted to an executed attempt:
``identified`` maps a scene object's name to {parameter: value}, and ``apply_identified(scene)`` sets them on every
scene perceived afterwards, over the remembered Q2-Q5 answers (which stay as the VLM gave them; the fitted values
are recorded in ``attempt_N/identification.json``).
"""

from __future__ import annotations

import json
import threading
from pathlib import Path
from typing import Any

from simpact.core.io import read_json
from simpact.perception.remembered import KnownObject, known_objects
from simpact.vlm.protocol import VLMReply, VLMRequest


def question_key(request: VLMRequest) -> str | None:
    """The identity of a perception question, independent of the image; None for any other request."""
    ctx = request.context or {}
    if request.role == "objects":
        return "objects|" + str(ctx.get("instruction", ""))
    if request.role == "physics" and ctx.get("question") and ctx.get("object_name"):
        return f"physics|{ctx['question']}|{ctx['object_name']}|{ctx.get('object_kind', '')}"
    return None


class PerceptionMemory:
    """Perception answers by question (see the module docstring); ``hits`` counts calls it saved."""

    def __init__(self) -> None:
        self.answers: dict[str, dict[str, str]] = {}  # question key -> {"text", "model"}
        self.hits = 0
        self.identified: dict[str, dict[str, float]] = {}  # scene object name -> {parameter: fitted value}
        self.known: dict[str, KnownObject] = {}  # scene object name -> the rigid object as first perceived
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return len(self.answers)

    def wrap(self, backend: Any) -> RememberingBackend:
        return RememberingBackend(backend, self)

    def remember(self, request: VLMRequest, reply: VLMReply) -> None:
        key = question_key(request)
        if key is None or not _valid(request, reply):
            return
        with self._lock:
            self.answers.setdefault(key, {"text": reply.text, "model": reply.model})

    def recall(self, request: VLMRequest) -> VLMReply | None:
        key = question_key(request)
        with self._lock:
            rec = self.answers.get(key) if key is not None else None
            if rec is not None:
                self.hits += 1
        if rec is None:
            return None
        parsed = None
        if request.schema is not None:
            try:
                parsed = request.schema.model_validate_json(rec["text"])
            except ValueError:
                parsed = None  # remembered from a reply whose text is not bare JSON: the caller parses it
        return VLMReply(text=rec["text"], parsed=parsed, model=rec["model"])

    def identify(self, values: dict[str, dict[str, float]]) -> None:
        """Remember fitted parameters (scene object name -> {parameter: value}); later fits of one replace it."""
        with self._lock:
            for name, params in values.items():
                self.identified.setdefault(name, {}).update({k: float(v) for k, v in params.items()})

    def apply_identified(self, scene: Any) -> Any:
        """``scene`` (a ``SceneSpec``) with the fitted parameters set on the objects of those names."""
        from simpact.planning.identify import apply_parameters

        with self._lock:
            values = {k: dict(v) for k, v in self.identified.items()}
        return apply_parameters(scene, values)

    def remember_objects(self, scene: Any) -> None:
        """Keep the rigid objects of ``scene`` (a ``SceneSpec``, planned from before an action): an object's size
        and colour as first perceived, its position as in the latest scene (where it stood before this action)."""
        with self._lock:
            for name, k in known_objects(scene).items():
                old = self.known.get(name)
                self.known[name] = k if old is None else old.model_copy(update={"position_m": k.position_m})

    def known_objects(self) -> dict[str, KnownObject]:
        with self._lock:
            return dict(self.known)

    def save_objects(self, path: str | Path) -> None:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        with self._lock:
            data = {name: k.model_dump(mode="json") for name, k in self.known.items()}
        p.write_text(json.dumps(data, indent=1), encoding="utf-8")

    def load_objects(self, path: str | Path) -> None:
        """Add the objects saved at ``path`` (a missing file adds none; an entry that does not validate is left out)."""
        data = read_json(path)
        with self._lock:
            for name, v in data.items() if isinstance(data, dict) else ():
                try:
                    self.known.setdefault(str(name), KnownObject.model_validate(v))
                except ValueError:
                    continue

    def save(self, path: str | Path) -> None:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        with self._lock:
            p.write_text(json.dumps(self.answers, indent=1), encoding="utf-8")

    def load(self, path: str | Path) -> None:
        """Add the answers saved at ``path`` (a missing or unreadable file adds none)."""
        data = read_json(path)
        with self._lock:
            for k, v in data.items() if isinstance(data, dict) else ():
                if isinstance(v, dict) and isinstance(v.get("text"), str):
                    self.answers.setdefault(str(k), {"text": v["text"], "model": str(v.get("model", ""))})


def _valid(request: VLMRequest, reply: VLMReply) -> bool:
    if request.schema is None:
        return False
    if isinstance(reply.parsed, request.schema):
        return True
    try:
        request.schema.model_validate_json(reply.text)
        return True
    except ValueError:
        return False


class RememberingBackend:
    """``inner`` behind a ``PerceptionMemory``: known perception questions are answered without a call."""

    def __init__(self, inner: Any, memory: PerceptionMemory):
        self.inner, self.memory = inner, memory
        self.name = getattr(inner, "name", type(inner).__name__)
        self.model = getattr(inner, "model", "")
        self.options = getattr(inner, "options", None)

    def __repr__(self) -> str:
        return f"RememberingBackend({self.inner!r}, {len(self.memory)} answers)"

    def complete(self, request: VLMRequest) -> VLMReply:
        known = self.memory.recall(request)
        if known is not None:
            return known
        reply = self.inner.complete(request)
        if isinstance(reply, VLMReply) and isinstance(reply.text, str):
            self.memory.remember(request, reply)
        return reply
