"""``simpact report RUN_DIR``: one HTML page of what a run did, standing alone by default."""

from __future__ import annotations

import click

from simpact.cli._common import emit, handle_errors, json_option


@click.command()
@click.argument("run_dir", type=click.Path(exists=True, file_okay=False))
@click.option(
    "--out", "out", type=click.Path(dir_okay=False), default=None, help="HTML file (default: RUN_DIR/report.html)."
)
@click.option(
    "--link-images",
    is_flag=True,
    help="Link the run directory's full-size images instead of inlining downscaled copies: a light page that "
    "needs the run directory beside it (default: inlined, the page stands alone).",
)
@click.option(
    "--image-width",
    "image_width_px",
    type=click.IntRange(min=32),
    default=None,
    help="Width in pixels that inlined images are downscaled to (default: 320).",
)
@json_option
@handle_errors
def report(run_dir, out, link_images, image_width_px, as_json):
    """Write an HTML page of RUN_DIR: a table and plots comparing the proposals, the chosen plan beside its
    parent, every VLM call with its images, prompt and reply, the verdicts, and totals over the whole run."""
    from simpact.planning.report import INLINE_WIDTH_PX, write_report

    width = image_width_px or INLINE_WIDTH_PX
    path = write_report(run_dir, out, link_images=link_images, image_width_px=width)
    size = path.stat().st_size
    emit(
        {"ok": True, "report": str(path), "bytes": size, "images": "linked" if link_images else f"inlined, {width} px"},
        as_json,
        f"wrote {path} ({size / 1e6:.1f} MB, images {'linked' if link_images else f'inlined at {width} px'})",
    )
