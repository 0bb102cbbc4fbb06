"""``simpact report RUN_DIR``: one HTML page of what a planning or demo run did, for a researcher to read.

At the top of each planning run a table compares every proposal (its origin, simulated outcome, verdict and
which one was executed); plots show each object's position and tilt over the actions for every rollout, the
judge's score by iteration and, for an executed attempt, the simulated beside the real outcome; the chosen plan
stands in the paper's action vocabulary beside its parent sample with the differences marked; every VLM call
opens to its images, its prompt in full and its reply pretty-printed; verdicts read as sentences and tables;
totals cover the whole run, resumed invocations included.

The page stands alone by default: images are inlined as JPEG at most 320 px wide (``images.INLINE_WIDTH_PX``)
and plots as SVG, so a lab run's page is a few MB; ``link_images=True`` links the full-size files relatively
instead (a page of a few hundred kB that needs the run directory beside it). Nothing is loaded from the network.
"""

from __future__ import annotations

from pathlib import Path

from simpact.planning.report.images import INLINE_WIDTH_PX, Images
from simpact.planning.report.rundata import is_run_dir, load_run
from simpact.planning.report.totals import record_invocation, resumed_sentence, run_call_totals


def render_report(
    run_dir: str | Path, link_base: str | Path | None = None, image_width_px: int = INLINE_WIDTH_PX
) -> str:
    """The HTML page of ``run_dir``. Images are inlined (at most ``image_width_px`` wide), or, with ``link_base``
    (the folder the page will be written to), linked relative to it."""
    from simpact.planning.report.page import render

    run = load_run(run_dir)
    return render(run, Images(Path(link_base) if link_base is not None else None, image_width_px))


def write_report(
    run_dir: str | Path,
    out: str | Path | None = None,
    *,
    link_images: bool = False,
    image_width_px: int = INLINE_WIDTH_PX,
) -> Path:
    """Write the page (default ``RUN_DIR/report.html``) and return its path; a directory that is not a run is
    refused before anything is written."""
    run = load_run(run_dir)  # refuses what is not a run directory
    path = Path(out) if out is not None else Path(run_dir) / "report.html"
    path.parent.mkdir(parents=True, exist_ok=True)
    from simpact.planning.report.page import render

    images = Images(path.parent if link_images else None, image_width_px)
    path.write_text(render(run, images), encoding="utf-8")
    return path


__all__ = [
    "INLINE_WIDTH_PX",
    "is_run_dir",
    "load_run",
    "record_invocation",
    "render_report",
    "resumed_sentence",
    "run_call_totals",
    "write_report",
]
