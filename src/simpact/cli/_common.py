"""Helpers shared by CLI commands: JSON output and turning SimpactError into a clean exit."""

from __future__ import annotations

import functools
import json
import sys

import click

from simpact.core import stop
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
    """Run a command so that SIGTERM, SIGHUP and Ctrl-C stop it cleanly (``simpact.core.stop``: the workers,
    bridge servers and Ray tasks it started are killed, what finished stays in its run directory) and exit
    128 + the signal's number; report SimpactError as one line (or one JSON object with --json) and exit 2,
    without a traceback."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        def fail(kind: str, message: str, code: int) -> None:
            if kwargs.get("as_json"):
                click.echo(json.dumps({"ok": False, "error": kind, "message": message}))
            else:
                click.echo(f"error: {message}", err=True)
            sys.exit(code)

        try:
            with stop.stoppable():
                return fn(*args, **kwargs)
        except SimpactError as exc:
            fail(type(exc).__name__, str(exc), 2)
        except stop.Terminated as exc:
            fail(
                "Terminated",
                f"{exc}; what finished is in the run directory, rerun the command to resume",
                128 + exc.signum,
            )
        except KeyboardInterrupt:
            fail("Interrupted", "interrupted (Ctrl-C); what finished is in the run directory, rerun to resume", 130)

    return wrapper
