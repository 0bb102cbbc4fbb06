"""Token counts and what a call cost, from a price table that ships as package data (``vlm/data/prices.json``).

Tokens come from the provider's usage fields (``VLMReply.input_tokens`` / ``output_tokens``); a backend that
reports none (manual, offline, replay, a server without usage) gets an estimate, marked as one: about four
characters a token for text, 258 tokens per started 768 x 768 tile of each image (Gemini's rule; others are of
the same order). Cost = tokens x the table's price per million; free backends (offline, manual, ...) and servers
on a loopback or private address cost nothing; a model the table does not price has an unknown cost (None).

The table: ``{"models": {"BACKEND:PATTERN": {"input": USD per Mtok, "output": USD per Mtok}, ...}}``, fnmatch
patterns on the model name, the longest matching pattern wins. ``SIMPACT_PRICES=FILE`` (or ``load_prices(path)``)
adds or replaces entries with a file of the same format.
"""

from __future__ import annotations

import fnmatch
import json
import math
import os
from dataclasses import dataclass
from functools import cache
from importlib import resources
from pathlib import Path
from typing import Any

from simpact.errors import ConfigError
from simpact.vlm.backends._common import is_local_url
from simpact.vlm.protocol import VLMReply, VLMRequest

PRICES_ENV = "SIMPACT_PRICES"
CHARS_PER_TOKEN = 4
TOKENS_PER_TILE = 258
TILE_PX = 768


@dataclass(frozen=True)
class Price:
    """US dollars per million input and output tokens, and the table entry it came from."""

    input_per_mtok: float
    output_per_mtok: float
    source: str  # the pattern, "free backend" or "local server"
    estimate: bool = False  # the table marks it as not read from a price list

    def cost(self, input_tokens: int, output_tokens: int) -> float:
        return (input_tokens * self.input_per_mtok + output_tokens * self.output_per_mtok) / 1e6


@dataclass(frozen=True)
class Usage:
    """One call's tokens and cost (None when the model has no price)."""

    input_tokens: int
    output_tokens: int
    estimated: bool
    cost_usd: float | None


class PriceTable:
    def __init__(self, models: dict[str, dict[str, Any]], free_backends: tuple[str, ...] = ()):
        self.models = dict(models)
        self.free_backends = tuple(free_backends)

    def price(self, backend: str, model: str, base_url: str | None = None) -> Price | None:
        """The price of ``backend:model``; None when the table does not know it."""
        if backend in self.free_backends:
            return Price(0.0, 0.0, "free backend")
        if base_url and is_local_url(base_url):
            return Price(0.0, 0.0, "local server")
        name = f"{backend}:{model}"
        hits = [p for p in self.models if fnmatch.fnmatchcase(name, p)]
        if not hits:
            return None
        pattern = max(hits, key=len)
        e = self.models[pattern]
        return Price(float(e["input"]), float(e["output"]), pattern, estimate="estimate" in e)


def _read(path: str | os.PathLike) -> dict[str, Any]:
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
        models = data["models"]
        for k, v in models.items():
            float(v["input"]), float(v["output"]), str(k)
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise ConfigError(
            f'{path} is not a price table ({{"models": {{"BACKEND:PATTERN": {{"input": USD per '
            f'million tokens, "output": ...}}}}}} expected): {exc}'
        ) from None
    return data


@cache
def _builtin() -> dict[str, Any]:
    return json.loads((resources.files("simpact.vlm") / "data" / "prices.json").read_text(encoding="utf-8"))


def load_prices(path: str | os.PathLike | None = None) -> PriceTable:
    """The shipped table, updated by ``$SIMPACT_PRICES`` and then by ``path`` when given."""
    base = _builtin()
    models = dict(base["models"])
    free = list(base.get("free_backends", ()))
    for extra in (os.environ.get(PRICES_ENV, "").strip() or None, path):
        if extra:
            data = _read(extra)
            models.update(data["models"])
            free += [b for b in data.get("free_backends", ()) if b not in free]
    return PriceTable(models, tuple(free))


def estimate_input_tokens(request: VLMRequest) -> int:
    """Text at four characters a token plus 258 tokens per started 768 px tile of each image."""
    text = math.ceil((len(request.system) + len(request.text)) / CHARS_PER_TOKEN)
    tiles = sum(math.ceil(im.shape[0] / TILE_PX) * math.ceil(im.shape[1] / TILE_PX) for im in request.images)
    return text + TOKENS_PER_TILE * tiles


def estimate_output_tokens(text: str) -> int:
    return math.ceil(len(text) / CHARS_PER_TOKEN)


def usage(request: VLMRequest, reply: VLMReply, price: Price | None) -> Usage:
    """The call's tokens (the provider's, else estimated) and its cost under ``price``."""
    tin, tout = int(reply.input_tokens or 0), int(reply.output_tokens or 0)
    estimated = tin == 0 and tout == 0
    if estimated:
        tin, tout = estimate_input_tokens(request), estimate_output_tokens(reply.text)
    return Usage(tin, tout, estimated, None if price is None else price.cost(tin, tout))
