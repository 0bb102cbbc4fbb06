"""Regenerate docs/images/report.png: a small lab demo with the offline stand-in, its report, and the top of that
page as headless Chromium shows it at 1280 px.

    python3 scripts/report_screenshot.py            # writes docs/images/report.png (and prints the report's sizes)
    python3 scripts/report_screenshot.py --keep DIR # also keeps the run directory and both reports in DIR

Needs Chromium (`bash scripts/install_system_deps.sh --browser`) and the repository's .venv (or any interpreter
with simpact installed). The run is the evaluation seed 100 of bowl_stacking with K = 4, K_max = 6 (about half a
minute on two cores); the offline stand-in is deterministic, so the picture changes only when the report does.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "docs" / "images" / "report.png"
WIDTH, HEIGHT = 1280, 2400
BROWSER_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--hide-scrollbars",
]


def simpact(*args: str) -> dict:
    r = subprocess.run([sys.executable, "-m", "simpact.cli.main", *args, "--json"], capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit(f"simpact {' '.join(args)} failed:\n{r.stdout}\n{r.stderr[-3000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def screenshot(page: Path, png: Path, profile: Path) -> None:
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        sys.exit("Chromium is not installed: bash scripts/install_system_deps.sh --browser")
    cmd = [exe, *BROWSER_FLAGS, f"--user-data-dir={profile}", f"--screenshot={png}", f"--window-size={WIDTH},{HEIGHT}"]
    subprocess.run([*cmd, page.resolve().as_uri()], check=True, capture_output=True, timeout=180)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--keep", type=Path, default=None, help="keep the run and its reports in this directory")
    ap.add_argument("--out", type=Path, default=OUT, help=f"the PNG to write (default {OUT.relative_to(ROOT)})")
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="simpact-report-")) if args.keep is None else args.keep
    run = work / "run"
    if run.exists():
        shutil.rmtree(run)
    simpact("demo", "bowl_stacking", "--seed", "100", "--out", str(run), "--k", "4", "--k-max", "6", "--vlm", "offline")
    full = simpact("report", str(run))
    light = simpact("report", str(run), "--link-images", "--out", str(run / "report_linked.html"))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    screenshot(Path(full["report"]), args.out, work / "chromium-profile")
    from PIL import Image

    with Image.open(args.out) as im:  # a palette PNG: a tenth of the bytes, no visible change for a page of text
        im.convert("RGB").quantize(colors=256, method=Image.Quantize.MEDIANCUT).save(args.out, optimize=True)
    print(
        f"report {full['bytes'] / 1e6:.2f} MB (images inlined, 320 px), {light['bytes'] / 1e6:.2f} MB with "
        f"--link-images; wrote {args.out} ({args.out.stat().st_size / 1e3:.0f} kB)"
    )
    if args.keep is None:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
