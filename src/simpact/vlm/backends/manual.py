"""The ``manual`` backend: a person or any outside program plays the VLM through files.

For each request it creates ``DIRECTORY/req_NNNN/`` (NNNN = 0001, 0002, ...) holding
    prompt.md      the system prompt, then the user text, then the list of attached images
    fig_0.png ...  the images under the names the text refers to (downscaled to image_max_side_px)
    schema.json    the strict JSON Schema the answer must follow (absent when the request has none)
    request.json   role, repeat (0, or which repetition of an identical request this is), image names,
                   max_output_tokens and the structured context (JSON)
and then polls every ``poll_s`` seconds for ``reply.json`` or ``reply.txt`` in that folder (write it, or
write elsewhere and rename it in; a file is read once its content is the same on two consecutive polls).
Its whole content is the model's answer: the usual policy parses, validates and, if needed, asks again in
``req_NNNN+1``. No reply within ``timeout_s`` is a ``VLMError`` naming the folder.
Use: ``--vlm manual`` with option ``directory``; e.g. paste prompt.md and the images into a chat UI.
"""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path
from typing import Any

from pydantic import Field

from simpact.core import stop
from simpact.core.io import atomic_write
from simpact.core.types import Frozen
from simpact.errors import VLMError
from simpact.vlm.backends._common import image_parts
from simpact.vlm.protocol import VLMReply, VLMRequest
from simpact.vlm.schemas import strict_json_schema

REPLY_FILES = ("reply.json", "reply.txt")


class ManualOptions(Frozen):
    directory: Path = Path("vlm_manual")
    model: str = "manual"
    poll_s: float = Field(0.5, gt=0)
    timeout_s: float = Field(3600.0, gt=0)
    image_max_side_px: int = Field(768, ge=16)


class ManualBackend:
    name = "manual"

    def __init__(self, **options: Any):
        self.options = ManualOptions(**options)
        self.model = self.options.model or "manual"
        self.directory = Path(self.options.directory)
        self._lock = threading.Lock()

    def __repr__(self) -> str:
        return f"ManualBackend(directory={str(self.directory)!r})"

    def _new_folder(self) -> Path:
        with self._lock:
            self.directory.mkdir(parents=True, exist_ok=True)
            n = 1 + max((int(p.name[4:]) for p in self.directory.glob("req_[0-9]*") if p.name[4:].isdigit()), default=0)
            folder = self.directory / f"req_{n:04d}"
            folder.mkdir()
            return folder

    def write_request(self, request: VLMRequest) -> Path:
        """Write ``request`` into a new ``req_NNNN`` folder and return it."""
        folder = self._new_folder()
        images = image_parts(request, self.options.image_max_side_px)
        for name, png in images:
            (folder / Path(name).name).write_bytes(png)
        listing = "\n".join(f"- {Path(n).name}" for n, _ in images) or "(none)"
        repeat = (
            f"This is repetition {request.repeat} of a request asked more than once in this run (a model "
            "sampled at temperature would answer each differently): give different plans.\n\n"
            if request.repeat
            else ""
        )
        prompt = (
            f"# System\n\n{request.system}\n\n# User\n\n{request.text}\n\n# Attached images\n\n{listing}\n\n"
            f"# How to answer\n\n{repeat}Write the answer into {folder / 'reply.json'} (JSON) or reply.txt.\n"
        )
        (folder / "prompt.md").write_text(prompt, encoding="utf-8")
        if request.schema is not None:
            (folder / "schema.json").write_text(json.dumps(strict_json_schema(request.schema), indent=2), "utf-8")
        meta = {
            "role": request.role,
            "repeat": request.repeat,
            "images": [Path(n).name for n, _ in images],
            "max_output_tokens": request.max_output_tokens,
            "context": request.context,
        }
        atomic_write(folder / "request.json", json.dumps(meta, indent=2, default=str))
        return folder

    def wait_reply(self, folder: Path) -> str:
        deadline = time.monotonic() + self.options.timeout_s
        seen: dict[str, str] = {}
        while True:
            for fname in REPLY_FILES:
                p = folder / fname
                try:
                    text = p.read_text(encoding="utf-8")
                except (OSError, UnicodeDecodeError):
                    continue
                if seen.get(fname) == text:
                    return text
                seen[fname] = text
            if time.monotonic() > deadline:
                raise VLMError(
                    f"no reply.json or reply.txt in {folder} within {self.options.timeout_s:.0f} s; "
                    "write one there (see prompt.md) or raise the manual backend's timeout_s"
                )
            stop.sleep(self.options.poll_s)  # a stop request (Ctrl-C, SIGTERM) ends the wait at once

    def complete(self, request: VLMRequest) -> VLMReply:
        t0 = time.perf_counter()
        folder = self.write_request(request)
        text = self.wait_reply(folder)
        return VLMReply(text=text, model=self.model, latency_s=time.perf_counter() - t0)
