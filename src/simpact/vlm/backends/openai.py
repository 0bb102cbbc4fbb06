"""The ``openai`` backend: OpenAI and every OpenAI-compatible server (vLLM, Ollama, llama.cpp, Gemini's endpoint).

``--vlm openai:MODEL --base-url http://127.0.0.1:8000/v1`` talks to a local server; the key is read from
``OPENAI_API_KEY`` and may be absent for a local (loopback or private-network) ``base_url``, where the
placeholder "not-needed" is sent. Images go as PNG data-URL ``image_url`` parts, each preceded by its name.
Structured output: ``structured="json_schema"`` (strict schema, default), ``"json_object"`` (JSON mode) or
``"none"``. The SDK's own retries are off: ``simpact.vlm.policy`` retries.
"""

from __future__ import annotations

import base64
import time
from typing import Any

from simpact._optional import require
from simpact.vlm.backends._common import LOCAL_PLACEHOLDER_KEY, api_key, describe, image_parts, is_local_url
from simpact.vlm.models import request_shape
from simpact.vlm.options import OpenAIOptions, default_model
from simpact.vlm.protocol import VLMReply, VLMRequest
from simpact.vlm.schemas import strict_json_schema


class OpenAIBackend:
    name = "openai"

    def __init__(self, **options: Any):
        self.options = OpenAIOptions(**options)
        self.model = self.options.model or default_model("openai")
        local = is_local_url(self.options.base_url)
        key = api_key(("OPENAI_API_KEY",), "openai", optional=local) or LOCAL_PLACEHOLDER_KEY
        sdk = require("openai", "the openai VLM backend")
        self._client = sdk.OpenAI(
            api_key=key, base_url=self.options.base_url, timeout=self.options.timeout_s, max_retries=0
        )
        # api.openai.com wants max_completion_tokens (reasoning models reject max_tokens); servers copying the
        # older API (Ollama, llama.cpp) know only max_tokens.
        self._tokens_field = "max_completion_tokens" if self.options.base_url is None else "max_tokens"

    def __repr__(self) -> str:
        return describe(self)

    def build_messages(self, request: VLMRequest) -> list[dict[str, Any]]:
        content: list[dict[str, Any]] = [{"type": "text", "text": request.text}]
        for name, png in image_parts(request, self.options.image_max_side_px):
            content.append({"type": "text", "text": f"Image {name}:"})
            url = "data:image/png;base64," + base64.b64encode(png).decode("ascii")
            content.append({"type": "image_url", "image_url": {"url": url}})
        msgs: list[dict[str, Any]] = [{"role": "system", "content": request.system}] if request.system else []
        return msgs + [{"role": "user", "content": content}]

    def _response_format(self, request: VLMRequest) -> dict[str, Any] | None:
        if request.schema is None or self.options.structured == "none":
            return None
        if self.options.structured == "json_object":
            return {"type": "json_object"}
        return {
            "type": "json_schema",
            "json_schema": {
                "name": request.schema.__name__,
                "schema": strict_json_schema(request.schema),
                "strict": True,
            },
        }

    def complete(self, request: VLMRequest) -> VLMReply:
        kwargs: dict[str, Any] = {
            "model": self.model,
            "messages": self.build_messages(request),
            self._tokens_field: request.max_output_tokens,
        }
        temperature = request.temperature if request.temperature is not None else self.options.temperature
        if temperature is not None and request_shape(self.model).sampling:  # reasoning models reject it
            kwargs["temperature"] = temperature
        fmt = self._response_format(request)
        if fmt is not None:
            kwargs["response_format"] = fmt
        t0 = time.perf_counter()
        resp = self._client.chat.completions.create(**kwargs)
        latency = time.perf_counter() - t0
        msg = resp.choices[0].message if resp.choices else None
        text = (msg.content or getattr(msg, "refusal", None) or "") if msg is not None else ""
        usage = resp.usage
        return VLMReply(
            text=text,
            model=resp.model or self.model,
            input_tokens=int(getattr(usage, "prompt_tokens", 0) or 0),
            output_tokens=int(getattr(usage, "completion_tokens", 0) or 0),
            latency_s=latency,
        )
