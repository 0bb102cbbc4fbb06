"""Helpers shared by CLI commands: JSON output, one error shape for every failure (usage errors included), the
shared ``--seed`` option, and turning SimpactError into a clean exit."""

from __future__ import annotations

import functools
import json
import sys
from collections.abc import Sequence
from typing import Any

import click

from simpact.core import stop
from simpact.errors import SimpactError

DEFAULT_SEED = 100  # lab seeds 0-99 are for development: a command run without --seed is an evaluation run

seed_option = click.option(
    "--seed",
    type=int,
    default=DEFAULT_SEED,
    show_default=True,
    help="World seed; lab seeds 0-99 are for development, all others for evaluation.",
)
json_option = click.option("--json", "as_json", is_flag=True, help="Print one JSON object (errors too).")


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


def fail(kind: str, message: str, code: int, as_json: bool) -> None:
    """Report a failure and exit: ``{"ok": false, "error": kind, "message": ...}`` with --json, else one line on
    stderr."""
    if as_json:
        click.echo(json.dumps({"ok": False, "error": kind, "message": message}))
    else:
        click.echo(f"error: {message}", err=True)
    sys.exit(code)


def handle_errors(fn):
    """Run a command so that SIGTERM, SIGHUP and Ctrl-C stop it cleanly (``simpact.core.stop``: the workers,
    bridge servers and Ray tasks it started are killed, what finished stays in its run directory) and exit
    128 + the signal's number; report SimpactError as one line (or one JSON object with --json) and exit 2,
    without a traceback."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        as_json = bool(kwargs.get("as_json"))
        try:
            with stop.stoppable():
                return fn(*args, **kwargs)
        except SimpactError as exc:
            fail(type(exc).__name__, str(exc), 2, as_json)
        except stop.Terminated as exc:
            stop.exit_within(10.0, 128 + exc.signum)
            fail(
                "Terminated",
                f"{exc}; what finished is in the run directory, rerun the command to resume",
                128 + exc.signum,
                as_json,
            )
        except KeyboardInterrupt:
            stop.exit_within(10.0, 130)
            fail(
                "Interrupted",
                "interrupted (Ctrl-C); what finished is in the run directory, rerun to resume",
                130,
                as_json,
            )

    return wrapper


class Group(click.Group):
    """A command group that answers an unknown command with the closest one and the valid ones."""

    def resolve_command(self, ctx: click.Context, args: list[str]) -> tuple[Any, Any, list[str]]:
        name = args[0] if args else ""
        if name and not name.startswith("-") and self.get_command(ctx, name) is None:
            from simpact.core.registry import did_you_mean

            valid = self.list_commands(ctx)
            ctx.fail(f"no such command {name!r}{did_you_mean(name, valid)}; commands: {', '.join(valid)}")
        return super().resolve_command(ctx, args)


class MainGroup(Group):
    """The top-level group: with ``--json`` anywhere on the line a usage error (an unknown option, a missing
    argument, a bad value) is printed as the same one JSON object as every other error, and exits 2."""

    def main(
        self,
        args: Sequence[str] | None = None,
        prog_name: str | None = None,
        complete_var: str | None = None,
        standalone_mode: bool = True,
        **extra: Any,
    ) -> Any:
        argv = list(sys.argv[1:] if args is None else args)
        if not standalone_mode:
            return super().main(argv, prog_name, complete_var, standalone_mode, **extra)
        try:
            rv = super().main(argv, prog_name, complete_var, False, **extra)
        except click.ClickException as exc:
            if "--json" not in argv:
                exc.show()
                sys.exit(exc.exit_code)
            where = getattr(exc, "ctx", None)
            hint = f"; see `{where.command_path} --help`" if where is not None else ""
            fail(type(exc).__name__, exc.format_message().rstrip(".") + hint, exc.exit_code, True)
        except click.Abort:
            click.echo("Aborted!", err=True)
            sys.exit(1)
        sys.exit(rv if isinstance(rv, int) else 0)


class Progress:
    """Progress on stderr while long work runs, unless ``--json``: a spinner with the latest message and the
    time elapsed; ``keep=True`` also leaves each message as a line (a bench's finished trials)."""

    def __init__(self, enabled: bool, keep: bool = False):
        self.enabled, self.keep = enabled, keep
        self._bar: Any = None
        self._task: Any = None

    def __enter__(self) -> Progress:
        if self.enabled:
            from rich.console import Console
            from rich.progress import Progress as Bar
            from rich.progress import SpinnerColumn, TextColumn, TimeElapsedColumn

            self._bar = Bar(
                SpinnerColumn(),
                TextColumn("{task.description}"),
                TimeElapsedColumn(),
                console=Console(stderr=True),
                transient=True,
            )
            self._bar.__enter__()
            self._task = self._bar.add_task("starting", total=None)
        return self

    def __call__(self, message: str) -> None:
        if self._bar is not None:
            self._bar.update(self._task, description=message)
            if self.keep:
                self._bar.console.print(message, highlight=False)

    def __exit__(self, *exc: Any) -> None:
        if self._bar is not None:
            self._bar.__exit__(*exc)
