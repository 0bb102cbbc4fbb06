"""``simpact report RUN_DIR``: a self-contained HTML page of what a run did."""

from __future__ import annotations

import click

from simpact.cli._common import emit, handle_errors


@click.command()
@click.argument("run_dir", type=click.Path(exists=True, file_okay=False))
@click.option(
    "--out", "out", type=click.Path(dir_okay=False), default=None, help="HTML file (default RUN_DIR/report.html)."
)
@click.option(
    "--inline/--link",
    "inline",
    default=None,
    help="Inline images as base64 (default when --out lies outside RUN_DIR) or link them relatively.",
)
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
@handle_errors
def report(run_dir, out, inline, as_json):
    """Write an HTML page showing the proposals, rollouts, VLM reasoning, verdicts and timings of RUN_DIR."""
    from simpact.planning.report import write_report

    path = write_report(run_dir, out, inline)
    emit({"ok": True, "report": str(path), "bytes": path.stat().st_size}, as_json, f"wrote {path}")
