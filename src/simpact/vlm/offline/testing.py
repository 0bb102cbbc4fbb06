"""Context builders for tests and tuning scripts: a ``SceneSpec`` and ``Rollout`` as the request context.

The planner's own builder is ``simpact.planning.context.scene_context`` (same format: the context-format
brief); this one exists so that the offline backend can be tested and tuned without the planner.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from simpact.core.scene import SceneSpec
from simpact.sim.context import rollout_context
from simpact.sim.protocol import Rollout
from simpact.vlm.offline.plan import yaw_of


def _r(v, nd: int = 4) -> list[float]:
    return [round(float(x), nd) for x in np.asarray(v).ravel()]


def scene_context(scene: SceneSpec, roles: dict[str, str] | None = None, names: list[str] | None = None) -> dict[str, Any]:
    objs: dict[str, Any] = {}
    for o in scene.objects:
        if names is not None and o.name not in names:
            continue
        objs[o.name] = {"kind": "rigid", "shape": o.shape, "position": _r(o.pose.position),
                        "orientation": _r(o.pose.quat_wxyz), "yaw": round(yaw_of(o.pose.quat_wxyz), 4),
                        "size": _r(o.size_m)}
    for d in scene.deformables:
        if names is not None and d.name not in names:
            continue
        P = d.points
        e: dict[str, Any] = {"kind": "deformable", "solver": d.solver, "material": d.material.model,
                             "position": _r(P.mean(0)), "keypoints": [_r(p) for p in P[:: max(1, len(P) // 40)]],
                             "bbox": {"min": _r(P.min(0)), "max": _r(P.max(0))}}
        if d.solver == "pd":
            e["centerline"] = [_r(p) for p in P[:: max(1, len(P) // 20)]]
            e["ends"] = [_r(P[0]), _r(P[-1])]
        objs[d.name] = e
    g = scene.gripper
    ctx: dict[str, Any] = {
        "gripper": {"position": _r(g.start.position), "orientation": _r(g.start.quat_wxyz), "width": g.start_width_m},
        "workspace": {"x": list(scene.workspace.x), "y": list(scene.workspace.y), "z": list(scene.workspace.z)},
        "table_z": 0.0, "objects": objs,
    }
    if roles:
        ctx["object_roles"] = dict(roles)
    if scene.cameras:
        c = scene.cameras[0]
        ctx["camera"] = {"T_world_cam": [_r(row) for row in c.T], "width": c.intrinsics.width,
                         "height": c.intrinsics.height}
    return ctx


def rollout_entry(index: int, proposal: dict, rollout: Rollout | None, names: list[str], error: str | None = None) -> dict:
    if rollout is None:
        return {"index": index, "proposal": proposal, "context": {"snapshots": [], "ok": False, "failure": None},
                "initial": {}, "verdict": None, "error": error}
    ctx = rollout_context(rollout, names, screenshots=False)
    init = rollout.initial.to_context()
    init["objects"] = {n: o for n, o in init["objects"].items() if n in names}
    return {"index": index, "proposal": proposal, "context": ctx, "initial": init, "verdict": None, "error": error}
