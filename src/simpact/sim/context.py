"""The paper's rollout context ("Example rollout context", supplementary): JSON plus screenshots on disk.

``rollout.json`` holds ``timestamp``, ``object_names``, ``waypoints`` (position, orientation as w, x, y, z,
gripper_width, duration) and ``snapshots`` (waypoint_index, gripper position/orientation/width, each object's
position/orientation — or keypoints and bbox for deformables — and the screenshot file name). simpact adds
``ok``, ``failure``, ``solver`` and ``contacts`` beside them.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from simpact.sim.protocol import Rollout

SCREENSHOT_NAME = "rollout_screenshot_{i}.png"


def rollout_context(
    rollout: Rollout, object_names: Sequence[str] | None = None, timestamp: str | None = None, screenshots: bool = True
) -> dict[str, Any]:
    names = list(object_names) if object_names is not None else list(rollout.initial.objects)
    snaps = []
    for i, s in enumerate(rollout.snapshots):
        shot = SCREENSHOT_NAME.format(i=i) if screenshots and s.screenshot is not None else None
        d = s.to_context(shot)
        d["objects"] = {n: o for n, o in d["objects"].items() if n in names}
        snaps.append(d)
    return {
        "timestamp": timestamp or time.strftime("%Y%m%d_%H%M%S"),
        "object_names": names,
        "waypoints": [w.to_context() for w in rollout.waypoints],
        "snapshots": snaps,
        "ok": rollout.ok,
        "failure": rollout.failure,
        "solver": rollout.solver,
        "contacts": dict(rollout.contacts),
    }


def write_rollout_dir(
    rollout: Rollout,
    out_dir: str | Path,
    object_names: Sequence[str] | None = None,
    *,
    timestamp: str | None = None,
    animation: str | None = None,
    fps: int = 15,
) -> Path:
    """Write ``rollout.json``, one PNG per snapshot and, if asked, ``rollout.gif`` (or ``.mp4``) of the frames.

    The JSON is written last, atomically, so a directory with ``rollout.json`` is always complete.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    for i, s in enumerate(rollout.snapshots):
        if s.screenshot is not None:
            Image.fromarray(s.screenshot).save(out / SCREENSHOT_NAME.format(i=i), compress_level=1)
    if rollout.initial.screenshot is not None:
        Image.fromarray(rollout.initial.screenshot).save(out / "rollout_screenshot_initial.png", compress_level=1)
    ctx = rollout_context(rollout, object_names, timestamp)
    if animation:
        frames = list(rollout.frames) or [s.screenshot for s in rollout.snapshots if s.screenshot is not None]
        if frames:
            ctx["animation"] = write_animation(frames, out / f"rollout.{animation}", fps=fps).name
    tmp = out / "rollout.json.tmp"
    tmp.write_text(json.dumps(ctx, indent=1))
    tmp.replace(out / "rollout.json")
    return out


def write_animation(frames: Sequence[np.ndarray], path: Path, fps: int = 15) -> Path:
    path = Path(path)
    if path.suffix == ".mp4":
        from simpact._optional import require

        iio = require("imageio", "MP4 animations")
        iio.mimsave(path, list(frames), fps=fps)
        return path
    imgs = [Image.fromarray(f) for f in frames]
    imgs[0].save(path, save_all=True, append_images=imgs[1:], duration=int(1000 / fps), loop=0, optimize=False)
    return path


def load_rollout_context(out_dir: str | Path) -> dict[str, Any]:
    return json.loads((Path(out_dir) / "rollout.json").read_text())
