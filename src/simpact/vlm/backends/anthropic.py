"""The ``anthropic`` backend (Claude) with the official SDK.

Structured output (``structured="tool"``, default): the reply schema becomes the ``input_schema`` of one tool,
``answer``, which the model is forced to call (``tool_choice``); the tool input is the answer, serialized back
to JSON text so that the common policy validates it like any other reply. ``structured="none"`` relies on the
prompt's JSON instruction. Images are base64 PNG source blocks, each preceded by its name. Key:
``ANTHROPIC_API_KEY``. The SDK's own retries are off: ``simpact.vlm.policy`` retries.
"""

from __future__ import annotations

import base64
import json
import time
from typing import Any

from simpact._optional import require
from simpact.vlm.backends._common import api_key, describe, image_parts
from simpact.vlm.models import request_shape
from simpact.vlm.options import AnthropicOptions, default_model
from simpact.vlm.protocol import VLMReply, VLMRequest
from simpact.vlm.schemas import strict_json_schema

TOOL_NAME = "answer"


class AnthropicBackend:
    name = "anthropic"

    def __init__(self, **options: Any):
        self.options = AnthropicOptions(**options)
        self.model = self.options.model or default_model("anthropic")
        key = api_key(("ANTHROPIC_API_KEY",), "anthropic")
        sdk = require("anthropic", "the anthropic VLM backend")
        self._client = sdk.Anthropic(
            api_key=key, base_url=self.options.base_url, timeout=self.options.timeout_s, max_retries=0
        )

    def __repr__(self) -> str:
        return describe(self)

    def build_content(self, request: VLMRequest) -> list[dict[str, Any]]:
        content: list[dict[str, Any]] = []
        for name, png in image_parts(request, self.options.image_max_side_px):
            content.append({"type": "text", "text": f"Image {name}:"})
            content.append(
                {
                    "type": "image",
                    "source": {
                        "type": "base64",
                        "media_type": "image/png",
                        "data": base64.b64encode(png).decode("ascii"),
                    },
                }
            )
        content.append({"type": "text", "text": request.text})
        return content

    def complete(self, request: VLMRequest) -> VLMReply:
        kwargs: dict[str, Any] = {
            "model": self.model,
            "max_tokens": request.max_output_tokens,
            "messages": [{"role": "user", "content": self.build_content(request)}],
        }
        if request.system:
            kwargs["system"] = request.system
        # No temperature: anthropic 2.x's messages.create takes no sampling parameters (2.22: a TypeError), so
        # request_shape says so for every Claude model and a temperature option is dropped here.
        temperature = request.temperature if request.temperature is not None else self.options.temperature
        if temperature is not None and request_shape(self.model).sampling:
            kwargs["temperature"] = min(temperature, 1.0)  # for a Claude-compatible server that still takes one
        if request.schema is not None and self.options.structured == "tool":
            kwargs["tools"] = [
                {
                    "name": TOOL_NAME,
                    "description": f"Return the {request.role} answer.",
                    "input_schema": strict_json_schema(request.schema),
                }
            ]
            kwargs["tool_choice"] = {"type": "tool", "name": TOOL_NAME}
        t0 = time.perf_counter()
        resp = self._client.messages.create(**kwargs)
        latency = time.perf_counter() - t0
        text = ""
        for block in resp.content:
            if getattr(block, "type", "") == "tool_use":
                text = json.dumps(block.input)
                break
        else:
            text = "".join(getattr(b, "text", "") for b in resp.content if getattr(b, "type", "") == "text")
        usage = resp.usage
        return VLMReply(
            text=text,
            model=resp.model or self.model,
            input_tokens=int(getattr(usage, "input_tokens", 0) or 0),
            output_tokens=int(getattr(usage, "output_tokens", 0) or 0),
            latency_s=latency,
        )
