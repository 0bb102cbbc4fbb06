"""The offline strategy for instructions like the shape_dough task's (a stand-in, not a VLM)."""

from __future__ import annotations

import math
import re

import numpy as np

from simpact.offline import gates
from simpact.offline.plan import opening_yaw
from simpact.offline.strategies.base import (
    Judgement,
    OfflineTask,
    closeness,
    final_objects,
    the_deformable,
)


# ---- shape_dough ------------------------------------------------------------------------------------------------
def footprint_sides(points_xy) -> tuple[float, float, float]:
    """(long side, short side, heading of the long side in rad) of the minimum-area rectangle around ``points_xy``."""
    from scipy.spatial import ConvexHull

    P = np.asarray(points_xy, float)[:, :2]
    try:
        H = P[ConvexHull(P).vertices]
    except Exception:  # noqa: BLE001 - degenerate (collinear) footprints
        H = P
    best = None
    for i in range(len(H)):
        e = H[(i + 1) % len(H)] - H[i]
        if np.linalg.norm(e) < 1e-9:
            continue
        a = math.atan2(e[1], e[0])
        R = np.array([[math.cos(a), math.sin(a)], [-math.sin(a), math.cos(a)]])
        Q = H @ R.T
        ext = Q.max(0) - Q.min(0)
        if best is None or ext[0] * ext[1] < best[0]:
            best = (ext[0] * ext[1], ext[0], ext[1], a)
    if best is None:
        return 0.0, 0.0, 0.0
    _, a_len, b_len, a = best
    return (a_len, b_len, a) if a_len >= b_len else (b_len, a_len, a + math.pi / 2)


class DoughTask(OfflineTask):
    """Two perpendicular squeezes between the paddles: across the long side down to ``close`` x the mean side
    (the dough springs back and bulges sideways), then across the other side to ``second`` x the short side,
    evening out what the first made longer (a single squeeze only swaps the long axis).

    Parameters: ``close`` the first closing width over the footprint's mean side, ``second`` the second
    closing width over the short side, ``z_frac`` the paddle height as a fraction of the dough's height.
    """

    name = "shape_dough"
    pattern = re.compile(r"\bsqueeze\b.*\bsquare\b", re.I | re.S)
    defaults = {"close": gates.DOUGH_FIRST_CLOSE, "second": gates.DOUGH_SECOND_CLOSE, "z_frac": 0.4}
    ranges = {"close": (0.62, 0.78), "second": (0.85, 1.05), "z_frac": (0.3, 0.5)}

    def _dough(self, view):
        return the_deformable(view, "dough play doh", "dough")

    def build(self, view, instruction, p):
        dough = self._dough(view)
        o = view.objects[dough]
        K = np.asarray(o["keypoints"], float)
        long_, short, a = footprint_sides(K)
        c = np.asarray(o["position"], float)
        h = float(o["bbox"]["max"][2])
        z = max(p["z_frac"] * h, 0.008)
        first = min(p["close"] * 0.5 * (long_ + short), 0.1)
        hi = view.safe_z()
        plan = view.plan(
            f"squeeze {dough} across its long side ({long_ * 100:.1f} cm) to {first * 100:.1f} cm, "
            f"then across the other side"
        )
        plan.rotate(opening_yaw([math.cos(a), math.sin(a)]), "close the paddles along the long side").release(
            "open wide"
        )
        plan.to([*plan.p[:2], hi]).to(c[:2], "above the dough").z(z, "paddles beside it")
        plan.grip(first, "squeeze the long side below the mean side")
        plan.grip(first, "hold: plastic flow needs time").grip(first, "hold")
        plan.release("open").z(z + 0.06, "up")
        plan.rotate(opening_yaw([-math.sin(a), math.cos(a)]), "turn a quarter").z(z, "paddles beside it again")
        second = min(max(p["second"] * short, first), 0.1)
        plan.grip(second, "squeeze the side the first squeeze widened").grip(second, "hold").grip(second, "hold")
        plan.release("open").z(hi, "retract")
        return plan

    def _measure(self, view, entry):
        dough = self._dough(view)
        objs = final_objects(entry)
        return footprint_sides(np.asarray(objs[dough]["keypoints"], float)) if dough in objs else None

    def judge(self, view, instruction, entry):
        s = self._measure(view, entry)
        if s is None or s[1] <= 0:
            return Judgement(False, "the dough is missing from the final state", 0.0)
        ratio = s[0] / s[1]
        ok = ratio <= gates.DOUGH_MAX_SIDE_RATIO
        a0 = footprint_sides(np.asarray(view.objects[self._dough(view)]["keypoints"], float))[2]
        same_axis = abs(math.cos(s[2] - a0)) >= math.cos(math.pi / 4)
        why = (
            f"footprint {s[0] * 100:.1f} x {s[1] * 100:.1f} cm, side ratio {ratio:.2f} "
            f"(needs <= {gates.DOUGH_MAX_SIDE_RATIO})"
        )
        return Judgement(
            ok,
            ("square enough: " if ok else "not square: ") + why,
            1.0 if ok else 0.9 * closeness(ratio - 1.0, 0.5),
            {"side_ratio": ratio, "same_axis": float(same_axis)},
        )

    def correct(self, view, instruction, params, j):
        p = dict(params)
        r = j.metrics.get("side_ratio", 1.0)
        if r > gates.DOUGH_MAX_SIDE_RATIO:
            # still long along the original axis: the first squeeze was too weak; long across it: the second was.
            k = "close" if j.metrics.get("same_axis", 1.0) else "second"
            p[k] *= (1.0 / r) ** 0.5
        return self.clip(p)
