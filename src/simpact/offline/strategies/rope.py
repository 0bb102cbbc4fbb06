"""The offline strategy for instructions like the shape_rope task's (a stand-in, not a VLM)."""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from typing import Any

import numpy as np

from simpact.offline.plan import SceneView, unit
from simpact.offline.strategies.base import (
    Judgement,
    OfflineTask,
    closeness,
    final_objects,
    perp,
    released,
    sign,
    the_deformable,
)


# ---- shape_rope -------------------------------------------------------------------------------------------------
def _rope_line(obj: Mapping[str, Any]) -> np.ndarray:
    if obj.get("centerline"):
        return np.asarray(obj["centerline"], float)
    K = np.asarray(obj.get("keypoints") or [], float)  # order by a nearest-neighbour chain from an extreme point
    if len(K) < 2:
        return K
    i = int(np.argmax(np.linalg.norm(K[:, :2] - K[:, :2].mean(0), axis=1)))
    order, left = [i], set(range(len(K))) - {i}
    while left:
        j = min(left, key=lambda k: np.linalg.norm(K[k] - K[order[-1]]))
        order.append(j)
        left.discard(j)
    return K[order]


def _free_end(view: SceneView, rope: str, ends: np.ndarray) -> int:
    """Index of the rope's free end: perception's ``free_end`` if given, else the end farther from the nearest
    rigid object (the clamp holding the other end), else end 1."""
    o = view.objects[rope]
    if "free_end" in o:
        return int(o["free_end"])
    rigid = [np.asarray(r["position"], float)[:2] for r in view.objects.values() if r.get("kind") == "rigid"]
    if not rigid:
        return 1
    gap = [min(float(np.linalg.norm(e[:2] - r)) for r in rigid) for e in ends]
    return int(np.argmax(gap))


class RopeTask(OfflineTask):
    """Drag the rope's free end round a corner to the fixed end's side: a U of opening ``ratio`` (width / depth).

    Parameters: ``ratio`` the U's intended width over depth, ``side`` which side of the rope (sign).
    """

    name = "shape_rope"
    pattern = re.compile(r"\brope\b.*\bU\s*shape", re.I | re.S)
    defaults = {"ratio": 1.0, "side": 1.0}
    ranges = {"ratio": (0.8, 1.5), "side": (-1.0, 1.0)}  # measured: a planned ratio under 0.8 can fold to < 0.5

    def _rope(self, view):
        return the_deformable(view, "rope", "rope")

    def build(self, view, instruction, p):
        rope = self._rope(view)
        o = view.objects[rope]
        line = _rope_line(o)
        ends = np.asarray(o.get("ends") or [line[0], line[-1]], float)
        k = _free_end(view, rope, ends)
        free, fixed = ends[k], ends[1 - k]
        L = float(np.sum(np.linalg.norm(np.diff(line[:, :2], axis=0), axis=1)))
        u = unit(free[:2] - fixed[:2])
        n = perp(u) * sign(p["side"])
        d = L / (2.0 + p["ratio"] * (math.pi / 2 - 1.0))
        w = p["ratio"] * d
        hi = view.safe_z()
        z_grab = max(float(free[2]), 0.008)
        plan = view.plan(
            f"grab the free end of {rope} and lay it round to a U {w * 100:.0f} cm wide, {d * 100:.0f} cm deep"
        )
        plan.grip(0.04, "open").to([*plan.p[:2], hi]).to(free[:2], "above the free end").z(z_grab, "around the end")
        plan.grip(0.0, "hold the end").z(0.03, "lift it off the table")
        plan.to(fixed[:2] + u * d + n * w, "swing round the bottom of the U")
        plan.to(fixed[:2] + u * (0.2 * d) + n * w, "bring the end up beside the fixed end")
        plan.z(z_grab, "lay it down").release("let go").z(hi, "retract")
        return plan

    def judge(self, view, instruction, entry):
        from simpact.sim.measures.rope import U_RATIO_RANGE, rope_metrics

        rope = self._rope(view)
        objs = final_objects(entry)
        if rope not in objs:
            return Judgement(False, f"{rope} is missing from the final state", 0.0)
        m = rope_metrics(_rope_line(objs[rope]))
        lo, hi = U_RATIO_RANGE
        r = m["ratio"]
        ok = bool(m["is_u"]) and released(entry, 0.02)
        log_err = (
            0.0
            if lo <= r <= hi
            else min(abs(math.log(max(r, 1e-6) / lo)), abs(math.log(max(r, 1e-6) / hi)))
            if math.isfinite(r)
            else 5.0
        )
        side = "one side of the chord" if m["same_side"] else "crosses the chord"
        why = f"opening ratio {r:.2f} (needs {lo}-{hi}), {side}"
        return Judgement(
            ok,
            ("U shape: " if ok else "not a U: ") + why,
            1.0 if ok else 0.9 * closeness(log_err, 0.5) * (1.0 if m["same_side"] else 0.6),
            {"ratio": r if math.isfinite(r) else 1e6, "same_side": float(m["same_side"])},
        )

    def correct(self, view, instruction, params, j):
        p = dict(params)
        r = j.metrics.get("ratio", 1.0)
        if r > 2.0:
            p["ratio"] *= (1.2 / r) ** 0.5  # too shallow: deepen the U (narrower opening)
        elif r < 0.5:
            p["ratio"] *= (0.8 / max(r, 0.05)) ** 0.5  # too deep and narrow: widen it
        return self.clip(p)
