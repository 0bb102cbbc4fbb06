"""``simpact vlm check NAME[:MODEL]``: one tiny schema-constrained call telling whether a backend's key, model and
structured output work, with the model's reply time."""

from __future__ import annotations

import sys

import click

from simpact.cli._common import Group, emit, handle_errors, json_option
from simpact.cli._planning import parse_vlm_options


@click.group(cls=Group)
def vlm() -> None:
    """VLM backends: check that one works before planning with it."""


@vlm.command()
@click.argument("spec", metavar="NAME[:MODEL]")
@click.option(
    "--base-url",
    default=None,
    help="Server URL for OpenAI-compatible backends (vLLM, Ollama, ...; default: the provider's own).",
)
@click.option(
    "--vlm-option",
    "vlm_option",
    multiple=True,
    metavar="KEY=VALUE",
    help="A backend option, repeatable (as for `simpact plan`).",
)
@click.option(
    "--timeout",
    "timeout_s",
    type=float,
    default=20.0,
    show_default=True,
    help="Seconds the one call may take (a --vlm-option timeout_s=... wins).",
)
@json_option
@handle_errors
def check(spec, base_url, vlm_option, timeout_s, as_json):
    """Ask NAME[:MODEL] for one tiny JSON answer; exit 0 when key, model and structured output work, 1 if not."""
    from simpact.vlm.check import check as run_check

    options = parse_vlm_options(vlm_option)
    if base_url:
        options["base_url"] = base_url
    if "timeout_s" in options:  # the backend option wins over --timeout, as the help says
        timeout_s = float(options.pop("timeout_s"))
    r = run_check(spec, timeout_s=timeout_s, **options)
    took = f"{r.reply_s:.2f} s" if r.reply_s is not None else "-"
    human = "\n".join(
        [
            f"{r.spec}" + (f" at {r.base_url}" if r.base_url else ""),
            f"  key                {r.key}",
            f"  model              {r.model}",
            f"  structured output  {r.structured}",
            f"  reply time         {took}",
            ("OK: " if r.ok else "FAILED: ") + r.message,
        ]
    )
    emit(r.to_json(), as_json, human)
    if not r.ok:
        sys.exit(1)
