"""The VLM backend protocol: ``complete(request) -> reply``, both frozen value objects.

A request carries what a real VLM reads (system prompt, user text, images, an output schema) and, separately,
``context``: the same information as structured data (scene context, rollout contexts, final states). Real
backends send only the prompt, text and images; the offline stand-in reads only ``context`` (never images).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol, runtime_checkable

import numpy as np
from pydantic import BaseModel

Role = Literal["sample", "optimize", "judge", "select", "verify", "physics", "objects", "locate", "support", "check"]


@dataclass(frozen=True, eq=False)
class VLMRequest:
    role: Role
    system: str
    text: str
    images: tuple[np.ndarray, ...] = ()  # (H, W, 3) uint8 each, already downscaled
    image_names: tuple[str, ...] = ()  # e.g. "fig_0.png", referenced from the text
    schema: type[BaseModel] | None = None  # the reply must validate against this
    context: Mapping[str, Any] = field(default_factory=dict)  # structured twin of the prompt (JSON-able)
    temperature: float | None = None  # dropped for models that ignore or reject it (simpact.vlm.models)
    max_output_tokens: int = 8192
    # Which deliberate repetition of an identical request this is (sampling call i asks the same prompt again
    # for more proposals). Never sent; part of every request key, so repetitions stay distinct answers while
    # truly identical requests within a run are answered once.
    repeat: int = 0


@dataclass(frozen=True, eq=False)
class VLMReply:
    text: str  # the raw answer
    parsed: BaseModel | None = None  # validated against request.schema when one was given
    model: str = ""
    input_tokens: int = 0
    output_tokens: int = 0
    latency_s: float = 0.0


@runtime_checkable
class VLMBackend(Protocol):
    name: str
    model: str

    def complete(self, request: VLMRequest) -> VLMReply:
        """Answer one request. Transport errors raise; schema validation is the caller's policy."""
        ...
