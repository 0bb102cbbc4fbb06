"""The ``scripted`` backend: canned replies in order, for tests and examples.

Each item is a reply text, a ``VLMReply``, a callable ``f(request) -> str | VLMReply`` or an exception instance
(raised, to exercise the failure policy). Every request is kept in ``requests``. Running out is a ``VLMError``.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterable

from simpact.errors import VLMError
from simpact.vlm.protocol import VLMReply, VLMRequest

Script = str | VLMReply | BaseException | Callable[[VLMRequest], str | VLMReply]


class ScriptedBackend:
    name = "scripted"

    def __init__(self, replies: Iterable[Script] = (), *, model: str = "scripted", cycle: bool = False):
        self.model = model or "scripted"
        self.replies: list[Script] = list(replies)
        self.cycle = cycle
        self.requests: list[VLMRequest] = []
        self._i = 0
        self._lock = threading.Lock()

    def __repr__(self) -> str:
        return f"ScriptedBackend({len(self.replies)} replies, {len(self.requests)} requests so far)"

    def complete(self, request: VLMRequest) -> VLMReply:
        with self._lock:
            self.requests.append(request)
            if self._i >= len(self.replies) and not (self.cycle and self.replies):
                raise VLMError(
                    f"the scripted backend has no reply left for request {self._i + 1} "
                    f"(role {request.role!r}); give it more replies or cycle=True"
                )
            item = self.replies[self._i % len(self.replies)]
            self._i += 1
        if isinstance(item, BaseException):
            raise item
        if callable(item) and not isinstance(item, VLMReply):
            item = item(request)
        if isinstance(item, VLMReply):
            return item
        return VLMReply(text=str(item), model=self.model)
