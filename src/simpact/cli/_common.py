"""Helpers shared by CLI commands: JSON output and turning SimpactError into a clean exit."""

from __future__ import annotations

import functools
import json
import sys

import click

from simpact.errors import SimpactError


def emit(obj: dict, as_json: bool, human: str | None = None) -> None:
    """Print one JSON object (``--json``) or a human summary."""
    if as_json:
        click.echo(json.dumps(obj, default=_default))
    elif human is not None:
        click.echo(human)


def _default(o):
    try:
        import numpy as np

        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, np.ndarray):
            return o.tolist()
    except ImportError:
        pass
    return str(o)


def handle_errors(fn):
    """Report SimpactError as one line (or one JSON object with --json) and exit 2, without a traceback."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except SimpactError as exc:
            if kwargs.get("as_json"):
                click.echo(json.dumps({"ok": False, "error": type(exc).__name__, "message": str(exc)}))
            else:
                click.echo(f"error: {exc}", err=True)
            sys.exit(2)

    return wrapper
