"""The world's ground truth at a trial's start, and the first perception measured against it.

Where a world has ``ground_truth()`` (the lab's task worlds, Meta-World, ManiSkill), the bench writes its rigid
objects to the trial's ``ground_truth.json`` before planning; the planner never sees it. ``perception_check``
then matches each of them to the nearest object of the first perceived scene (``attempt_1/scene``, mapped to the
world frame by ``attempt_1/frame.json``): an object none comes within ``MATCH_M`` of is missed; a matched one is
off when its centre is more than ``POSITION_TOL_M`` away or a footprint side or the height differs by more than
``SIZE_TOL_M``. A trial judged successful in simulation that failed in the world is then a perception failure
when perception was off, and a sim-world disagreement otherwise.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from simpact.core.io import read_json

TRUTH_NAME = "ground_truth.json"
MATCH_M = 0.03
POSITION_TOL_M = 0.015
SIZE_TOL_M = 0.015


def rigid_truth(truth: Any) -> list[dict[str, Any]]:
    """A world's ground truth as a list of rigid objects {name, position_m, quat_wxyz, size_m} in its world frame:
    the bridges' list as it is, the lab's dict of poses (deformables left out)."""
    out: list[dict[str, Any]] = []
    if isinstance(truth, Mapping):
        for name, o in truth.items():
            if o.get("kind", "rigid") != "rigid" or "pose" not in o:
                continue
            pose = o["pose"]
            out.append(
                {
                    "name": str(name),
                    "position_m": [float(v) for v in pose.position],
                    "quat_wxyz": [float(v) for v in pose.quat_wxyz],
                    "size_m": [float(v) for v in o["size_m"]],
                }
            )
    elif isinstance(truth, (list, tuple)):
        for o in truth:
            if {"position_m", "quat_wxyz", "size_m"} <= set(o):
                out.append({k: o[k] for k in ("name", "position_m", "quat_wxyz", "size_m") if k in o})
    return out


def record_truth(world: Any, root: Path) -> None:
    """Write the world's rigid ground truth into the trial directory (once: a resumed trial keeps the first)."""
    from simpact.core.io import atomic_write

    get = getattr(world, "ground_truth", None)
    if get is None or (root / TRUTH_NAME).is_file():
        return
    try:
        objects = rigid_truth(get())
    except Exception:  # noqa: BLE001 - a world that cannot tell: no check, the categories stay coarser
        return
    import json

    atomic_write(root / TRUTH_NAME, json.dumps({"objects": objects}, indent=1))


def _extents(size, q_wxyz) -> tuple[np.ndarray, float]:
    """The sorted footprint sides and the height of a box of ``size`` at ``q`` (the object axis nearest z is up)."""
    from simpact.core import geometry as geo

    R = geo.quat_to_matrix(np.asarray(q_wxyz, float))
    up = int(np.argmax(np.abs(R[2, :])))
    s = np.asarray(size, float)
    return np.sort(np.delete(s, up)), float(s[up])


def perception_check(root: Path) -> dict[str, Any] | None:
    """The first perceived scene against the ground truth (None without either): per object the position and
    size errors, the missed ones, and ``off`` when any object was missed or off beyond the tolerances."""
    truth = read_json(root / TRUTH_NAME)
    scene = read_json(root / "attempt_1" / "scene" / "scene.json")
    frame = read_json(root / "attempt_1" / "frame.json")
    if not truth or not truth.get("objects") or scene is None or frame is None:
        return None
    from simpact.core import geometry as geo

    T = np.asarray(frame["T_world_table"], float)
    perceived = []
    for o in scene.get("objects") or []:
        Tp = geo.make_transform(geo.quat_to_matrix(np.asarray(o["pose"]["quat_wxyz"], float)), o["pose"]["position"])
        Tw = T @ Tp
        perceived.append((o["name"], Tw[:3, 3], o["size_m"], geo.matrix_to_quat(Tw[:3, :3])))
    rows: list[dict[str, Any]] = []
    used: set[int] = set()
    for g in truth["objects"]:
        p = np.asarray(g["position_m"], float)
        best = min(
            ((float(np.linalg.norm(q[1] - p)), i) for i, q in enumerate(perceived) if i not in used),
            default=(np.inf, -1),
        )
        if best[1] < 0 or best[0] > MATCH_M:
            rows.append({"object": g.get("name"), "matched": None})
            continue
        used.add(best[1])
        name, _, size, q = perceived[best[1]]
        fp_t, h_t = _extents(g["size_m"], g["quat_wxyz"])
        fp, h = _extents(size, q)
        size_err = float(max(np.max(np.abs(fp - fp_t)), abs(h - h_t)))
        rows.append(
            {
                "object": g.get("name"),
                "matched": name,
                "position_error_m": round(best[0], 4),
                "size_error_m": round(size_err, 4),
            }
        )
    off = any(
        r["matched"] is None or float(r["position_error_m"]) > POSITION_TOL_M or float(r["size_error_m"]) > SIZE_TOL_M
        for r in rows
    )
    return {"objects": rows, "off": bool(off)}
