"""The ``gemini`` backend with the official google-genai SDK (the paper's model family).

Key: ``GEMINI_API_KEY`` or ``GOOGLE_API_KEY``. ``timeout_s`` goes to ``HttpOptions.timeout`` in milliseconds;
the SDK does not retry unless told (we leave it so) and a timeout surfaces as the HTTP library's exception:
``simpact.vlm.policy`` classifies and retries both. Structured output: ``structured="json_schema"`` (default)
sends the strict JSON Schema as ``response_json_schema``; ``"response_schema"`` sends it as the SDK's OpenAPI-subset
``response_schema`` (older models/endpoints); ``"none"`` asks for JSON by MIME type only. Images are inline PNG
parts, each preceded by its name, in one user turn: the contents never end with a model turn (prefill), and no
temperature, top-p, top-k or penalty is sent to Gemini 3.6 and later (``simpact.vlm.models.request_shape``).
The default model is ``simpact.vlm.models.DEFAULT_MODELS["gemini"]`` (``SIMPACT_GEMINI_MODEL`` overrides it).
"""

from __future__ import annotations

import time
from typing import Any

from simpact._optional import require
from simpact.vlm.backends._common import api_key, describe, image_parts
from simpact.vlm.models import request_shape
from simpact.vlm.options import GeminiOptions, default_model
from simpact.vlm.protocol import VLMReply, VLMRequest
from simpact.vlm.schemas import strict_json_schema


def _openapi_subset(node: Any) -> Any:
    if isinstance(node, dict):
        return {k: _openapi_subset(v) for k, v in node.items() if k != "additionalProperties"}
    if isinstance(node, list):
        return [_openapi_subset(v) for v in node]
    return node


class GeminiBackend:
    name = "gemini"

    def __init__(self, **options: Any):
        self.options = GeminiOptions(**options)
        self.model = self.options.model or default_model("gemini")
        key = api_key(("GEMINI_API_KEY", "GOOGLE_API_KEY"), "gemini")
        genai = require("google.genai", "the gemini VLM backend")
        self._types = require("google.genai.types", "the gemini VLM backend")
        http = self._types.HttpOptions(base_url=self.options.base_url, timeout=int(self.options.timeout_s * 1000))
        self._client = genai.Client(api_key=key, http_options=http)

    def __repr__(self) -> str:
        return describe(self)

    def build_contents(self, request: VLMRequest) -> list[Any]:
        t = self._types
        parts: list[Any] = []
        for name, png in image_parts(request, self.options.image_max_side_px):
            parts.append(t.Part.from_text(text=f"Image {name}:"))
            parts.append(t.Part.from_bytes(data=png, mime_type="image/png"))
        parts.append(t.Part.from_text(text=request.text))
        return [t.Content(role="user", parts=parts)]

    def build_config(self, request: VLMRequest) -> Any:
        cfg: dict[str, Any] = {"max_output_tokens": request.max_output_tokens}
        if request.system:
            cfg["system_instruction"] = request.system
        temperature = request.temperature if request.temperature is not None else self.options.temperature
        if temperature is not None and request_shape(self.model).sampling:  # 3.6+ ignore it: not sent
            cfg["temperature"] = temperature
        if request.schema is not None:
            cfg["response_mime_type"] = "application/json"
            if self.options.structured == "json_schema":
                cfg["response_json_schema"] = strict_json_schema(request.schema)
            elif self.options.structured == "response_schema":  # OpenAPI subset: no additionalProperties
                cfg["response_schema"] = _openapi_subset(strict_json_schema(request.schema))
        return self._types.GenerateContentConfig(**cfg)

    def complete(self, request: VLMRequest) -> VLMReply:
        t0 = time.perf_counter()
        resp = self._client.models.generate_content(
            model=self.model, contents=self.build_contents(request), config=self.build_config(request)
        )
        latency = time.perf_counter() - t0
        text = ""
        for cand in resp.candidates or []:  # resp.text warns on non-text parts; join text parts, skip thoughts
            parts = cand.content.parts if cand.content and cand.content.parts else []
            text = "".join(p.text for p in parts if getattr(p, "text", None) and not getattr(p, "thought", False))
            break
        usage = resp.usage_metadata
        return VLMReply(
            text=text,
            model=getattr(resp, "model_version", None) or self.model,
            input_tokens=int(getattr(usage, "prompt_token_count", 0) or 0),
            output_tokens=int(getattr(usage, "candidates_token_count", 0) or 0),
            latency_s=latency,
        )
