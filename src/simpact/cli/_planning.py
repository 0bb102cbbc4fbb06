"""Options shared by `simpact plan` and `simpact demo`: the VLM backend and the planner config."""

from __future__ import annotations

from collections.abc import Callable

import click


def vlm_options(fn: Callable) -> Callable:
    fn = click.option(
        "--reuse",
        "reuse",
        type=click.Path(exists=True, dir_okay=False),
        default=None,
        help="Answer the requests this earlier transcript holds from it and ask the backend only for the others "
        "(re-recording a changed run; default: none).",
    )(fn)
    fn = click.option(
        "--record",
        "record",
        type=click.Path(dir_okay=False),
        default=None,
        help="Append every VLM exchange to this transcript (JSON Lines) for `--vlm replay` (default: none).",
    )(fn)
    fn = click.option(
        "--vlm-option",
        "vlm_option",
        multiple=True,
        metavar="KEY=VALUE",
        help="A backend option, repeatable: timeout_s=60, temperature=0, directory=DIR, "
        "image_max_side_px=1024, max_retries=2 (values parse as JSON, else text).",
    )(fn)
    fn = click.option(
        "--base-url",
        default=None,
        help="Server URL for OpenAI-compatible backends (vLLM, Ollama, ...; default: the provider's own).",
    )(fn)
    fn = click.option(
        "--vlm",
        "vlm_spec",
        default="offline",
        show_default=True,
        help="VLM backend NAME[:MODEL], e.g. gemini:MODEL, openai:MODEL --base-url URL.",
    )(fn)
    return fn


def planner_options(fn: Callable) -> Callable:
    fn = click.option(
        "--max-cost-usd",
        "max_cost_usd",
        type=float,
        default=None,
        help="Stop cleanly before a VLM call would take the run's cost above this (USD, from the "
        "price table; resumable; default: no limit).",
    )(fn)
    fn = click.option(
        "--max-calls",
        "max_calls",
        type=int,
        default=None,
        help="Stop cleanly before VLM call N + 1 (resumable with a higher limit; default: no limit).",
    )(fn)
    fn = click.option(
        "--concurrency", type=int, default=None, help="VLM calls in flight at most (default 8; 1 asks one at a time)."
    )(fn)
    fn = click.option("--workers", type=int, default=None, help="Rollout processes (default min(4, cores)).")(fn)
    fn = click.option("--k-max", "k_max", type=int, default=None, help="Proposals in all (default 13).")(fn)
    fn = click.option("--k", "k", type=int, default=None, help="Initial proposals (default 10).")(fn)
    fn = click.option(
        "--planner",
        "variant",
        default="simpact",
        show_default=True,
        help="Planner variant: simpact, no_sampler, no_sim, no_optimizer, cem.",
    )(fn)
    return fn


def parse_vlm_options(pairs) -> dict:
    """``("timeout_s=60", "directory=runs/q")`` -> ``{"timeout_s": 60, "directory": "runs/q"}``."""
    import json

    from simpact.errors import ConfigError

    out: dict = {}
    for pair in pairs or ():
        key, sep, value = str(pair).partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"options take KEY=VALUE (e.g. timeout_s=60), got {pair!r}")
        try:
            out[key.strip()] = json.loads(value)
        except ValueError:
            out[key.strip()] = value
    return out


def make_backend(
    vlm_spec: str, base_url: str | None, vlm_option=(), record: str | None = None, reuse: str | None = None
):
    """The backend NAME[:MODEL] with its options; answering from an earlier transcript first with ``reuse``,
    and wrapped to record a replayable transcript with ``record``."""
    from simpact.vlm.registry import get

    options = parse_vlm_options(vlm_option)
    if base_url:
        options["base_url"] = base_url
    backend = get(vlm_spec, **options)
    if reuse:
        from simpact.vlm.backends.replay import ReusingBackend

        backend = ReusingBackend(backend, reuse)
    if record:
        from simpact.vlm.backends.replay import RecordingBackend

        backend = RecordingBackend(backend, record)
    return backend


def make_config(
    variant: str,
    k: int | None,
    k_max: int | None,
    workers: int | None,
    concurrency: int | None = None,
    max_calls: int | None = None,
    max_cost_usd: float | None = None,
):
    from simpact.planning import PlannerConfig
    from simpact.planning.variants import get as get_variant

    get_variant(variant)  # unknown names fail here, listing the valid ones
    fields: dict = {"variant": variant}
    if k is not None:
        fields["k"] = k
        fields["k_max"] = max(k, k_max if k_max is not None else k + 3)
    elif k_max is not None:
        fields["k_max"] = k_max
    for name, value in (
        ("workers", workers),
        ("concurrency", concurrency),
        ("max_calls", max_calls),
        ("max_cost_usd", max_cost_usd),
    ):
        if value is not None:
            fields[name] = value
    try:
        return PlannerConfig(**fields)
    except ValueError as exc:
        from simpact.errors import ConfigError

        raise ConfigError(f"invalid planner options: {exc}") from exc
