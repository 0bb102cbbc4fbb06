"""Backend options: closed pydantic models, so a misspelt option fails loudly.

Default model names come from ``SIMPACT_<BACKEND>_MODEL`` (e.g. ``SIMPACT_GEMINI_MODEL``) when set, else from
``DEFAULT_MODELS`` (``simpact.vlm.models``, with the date they were chosen). API keys are never options: they are
read from the environment by the backend only.
"""

from __future__ import annotations

import os
from typing import Literal

from pydantic import Field

from simpact.core.types import Frozen
from simpact.vlm.models import DEFAULT_MODELS  # the paper's gemini-2.5-pro was shut down on 2026-12-01


def default_model(backend: str, fallback: str = "") -> str:
    """``$SIMPACT_<BACKEND>_MODEL`` if set, else the built-in default for ``backend`` (else ``fallback``)."""
    env = os.environ.get(f"SIMPACT_{backend.upper()}_MODEL", "").strip()
    return env or DEFAULT_MODELS.get(backend, fallback)


class BackendOptions(Frozen):
    """Options every network backend understands. ``model=""`` means the backend's default model."""

    model: str = ""
    base_url: str | None = None  # e.g. http://127.0.0.1:8000/v1 for vLLM, http://127.0.0.1:11434/v1 for Ollama
    timeout_s: float = Field(120.0, gt=0)
    max_retries: int = Field(4, ge=0)  # transport retries, applied by simpact.vlm.policy (SDK retries are off)
    # None: the request's, else the server's default; never sent to a model that ignores or rejects it
    temperature: float | None = Field(None, ge=0.0, le=2.0)
    image_max_side_px: int = Field(768, ge=16)  # images are downscaled to this longest side before sending


class GeminiOptions(BackendOptions):
    # "json_schema": GenerateContentConfig.response_json_schema (full JSON Schema, anyOf/null);
    # "response_schema": the same schema in the older OpenAPI-subset field; "none": JSON MIME type only.
    structured: Literal["json_schema", "response_schema", "none"] = "json_schema"


class OpenAIOptions(BackendOptions):
    # "json_schema": strict JSON-schema structured output; "json_object": JSON mode for servers without schema
    # support (older vLLM/llama.cpp/Ollama builds); "none": rely on the prompt and the repair loop.
    structured: Literal["json_schema", "json_object", "none"] = "json_schema"


class AnthropicOptions(BackendOptions):
    # "tool": a forced tool call whose input_schema is the reply schema (works on every Claude model that
    # supports tools); "none": the prompt asks for JSON and the repair loop enforces it.
    structured: Literal["tool", "none"] = "tool"
