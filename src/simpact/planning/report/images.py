"""Images in the report: inlined as downscaled JPEG data URLs (the default, a page that stands alone) or linked
relatively to the full-size files (``--link-images``, a light page that needs the run directory beside it)."""

from __future__ import annotations

import base64
import html
import io
import os
from dataclasses import dataclass, field
from pathlib import Path

INLINE_WIDTH_PX = 320  # inlined screenshots are at most this wide ...
JPEG_QUALITY = 80  # ... and JPEG at this quality: a lab run's page is a few MB, not the 20 MB of full PNGs


@dataclass
class Images:
    """Turns image files into ``<img>`` tags for one page. ``link_base`` (the folder the page is written to)
    links them relatively; without it they are inlined at most ``width_px`` wide. Each file is encoded once."""

    link_base: Path | None = None
    width_px: int = INLINE_WIDTH_PX
    _cache: dict[Path, str] = field(default_factory=dict)

    def src(self, path: Path) -> str:
        key = path.resolve()
        hit = self._cache.get(key)
        if hit is None:
            if self.link_base is not None:
                hit = Path(os.path.relpath(key, self.link_base.resolve())).as_posix()
            else:
                hit = _data_url(path, self.width_px)
            self._cache[key] = hit
        return hit

    def tag(self, path: Path | None, alt: str, cls: str = "", width_px: int | None = None) -> str:
        """An ``<img>`` of ``path``, or an empty string when the file is missing."""
        if path is None or not path.is_file():
            return ""
        c = f' class="{cls}"' if cls else ""
        w = f' style="width:{width_px}px"' if width_px else ""
        return f'<img src="{html.escape(self.src(path))}" alt="{html.escape(alt)}"{c}{w} loading="eager">'

    def describe(self) -> str:
        """One sentence on how this page holds its images (shown in the page)."""
        if self.link_base is not None:
            return "Images are linked to the run directory's files (full size): keep the page beside the run directory."
        return (
            f"Images are inlined, downscaled to at most {self.width_px} px wide (JPEG quality {JPEG_QUALITY}; "
            "animations as GIF); `simpact report --link-images` links the full-size files instead."
        )


def _data_url(path: Path, width_px: int) -> str:
    from PIL import Image

    with Image.open(path) as im:
        if path.suffix.lower() == ".gif":  # an animation: kept as it is
            return "data:image/gif;base64," + base64.b64encode(path.read_bytes()).decode("ascii")
        rgb = im.convert("RGB")
        if rgb.width > width_px:
            rgb = rgb.resize((width_px, max(1, round(rgb.height * width_px / rgb.width))), Image.Resampling.LANCZOS)
        buf = io.BytesIO()
        rgb.save(buf, format="JPEG", quality=JPEG_QUALITY, optimize=True)
    return "data:image/jpeg;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def svg_data_url(svg: str) -> str:
    return "data:image/svg+xml;base64," + base64.b64encode(svg.encode("utf-8")).decode("ascii")
