"""The ``simpact`` command. Each subcommand lives in its own module; this file only registers them."""

from __future__ import annotations

import importlib
import logging

import click

from simpact._version import __version__
from simpact.cli._common import MainGroup

# (module, attribute) of every subcommand; imported lazily so `simpact --help` stays fast.
_COMMANDS = {
    "lab": ("simpact.cli.lab", "lab"),
    "rollout": ("simpact.cli.rollout", "rollout"),
    "plan": ("simpact.cli.plan", "plan"),
    "demo": ("simpact.cli.demo", "demo"),
    "report": ("simpact.cli.report", "report"),
    "perceive": ("simpact.cli.perceive", "perceive_cmd"),
    "worlds": ("simpact.cli.worlds", "worlds"),
    "bench": ("simpact.cli.bench", "bench"),
    "capture": ("simpact.cli.capture", "capture"),
    "calibrate": ("simpact.cli.calibrate", "calibrate"),
    "vlm": ("simpact.cli.vlm", "vlm"),
}


class _LazyGroup(MainGroup):
    def list_commands(self, ctx):
        return sorted(_COMMANDS)

    def get_command(self, ctx, name):
        if name not in _COMMANDS:
            return None
        mod, attr = _COMMANDS[name]
        return getattr(importlib.import_module(mod), attr)


@click.group(cls=_LazyGroup)
@click.version_option(__version__, prog_name="simpact")
@click.option("-v", "--verbose", count=True, help="More log output (-vv for debug).")
def main(verbose: int) -> None:
    """simpact: plan robot manipulation with a VLM and physics simulation in the loop."""
    logging.basicConfig(
        level=[logging.WARNING, logging.INFO, logging.DEBUG][min(verbose, 2)],
        format="%(levelname)s %(name)s: %(message)s",
    )


if __name__ == "__main__":
    main()
