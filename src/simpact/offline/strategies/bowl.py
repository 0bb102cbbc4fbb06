"""The offline strategy for instructions like the bowl_stacking task's (a stand-in, not a VLM)."""

from __future__ import annotations

import re

import numpy as np

from simpact.offline import gates
from simpact.offline.strategies.base import (
    Judgement,
    OfflineTask,
    clear_of,
    closeness,
    final_objects,
    released,
    sign,
    size_in,
    tilt_deg,
)


# ---- bowl_stacking ----------------------------------------------------------------------------------------------
class BowlTask(OfflineTask):
    """Pinch the pink bowl's wall at its edge (fingers straddling the wall), carry it over the blue bowl, lower and
    release.

    Parameters: ``depth`` how far below the rim the fingers close, ``drop`` the release height above a resting
    stack, ``side`` which edge (sign), ``dx``/``dy`` a correction of the placement.
    """

    name = "bowl_stacking"
    pattern = re.compile(r"\bgrasp\b.*\bbowl\b.*\bstack", re.I | re.S)
    defaults = {"depth": 0.015, "drop": 0.01, "side": 1.0, "dx": 0.0, "dy": 0.0}
    ranges = {"depth": (0.008, 0.03), "drop": (0.0, 0.04), "side": (-1.0, 1.0)}
    WALL_M = gates.ASSUMED_WALL_M  # not in the scene context

    def _objects(self, view, instruction):
        m = re.search(r"grasp (?:the )?(.*?bowl)", instruction, re.I)
        n = re.search(r"with (?:the )?(.*?bowl)", instruction, re.I)
        pink = view.find(m.group(1) if m else "bowl", role="target", kind="rigid")
        blue = view.find(n.group(1) if n else "bowl", role="support", kind="rigid", exclude=[pink])
        return pink, blue

    def build(self, view, instruction, p):
        pink, blue = self._objects(view, instruction)
        cp, sp = view.pos(pink), view.size(pink)
        cb, sb = view.pos(blue), view.size(blue)
        s = sign(p["side"])
        off = np.array([0.0, -s * (sp[0] / 2 - self.WALL_M / 2), 0.0])  # TCP relative to the pink bowl's centre
        top = cp[2] + sp[2] / 2
        z_grasp = max(top - p["depth"], 0.01)
        dz_tcp = z_grasp - cp[2]
        carry = cb[2] + sb[2] / 2 + sp[2] + 0.04
        z_rest = cb[2] - sb[2] / 2 + self.WALL_M + sp[2] / 2 + 0.3 * sb[2]  # nested bowls rest partly raised
        goal = np.array([cb[0] + p["dx"], cb[1] + p["dy"], z_rest + p["drop"]]) + off
        hi = max(view.safe_z(), carry)
        plan = view.plan(f"pinch {pink}'s wall {p['depth'] * 100:.1f} cm below the rim and set it into {blue}")
        plan.grip(0.05, "open enough to straddle the wall").to([*plan.p[:2], hi]).to((cp + off)[:2], "above the edge")
        plan.z(z_grasp, "fingers around the wall").grip(0.0, "pinch the wall")
        plan.z(hi, "lift clear of the blue bowl").to(goal[:2], "pink centre over the blue centre")
        plan.z(goal[2] + dz_tcp, "lower it into the blue bowl").release("let go").z(hi, "retract")
        return plan

    def judge(self, view, instruction, entry):
        pink, blue = self._objects(view, instruction)
        objs = final_objects(entry)
        if pink not in objs or blue not in objs:
            return Judgement(False, "a bowl is missing from the final state", 0.0)
        pp, pb = np.asarray(objs[pink]["position"]), np.asarray(objs[blue]["position"])
        sb = size_in(view, objs, blue)
        rb, hb = sb[0] / 2, sb[2]
        dist = float(np.linalg.norm(pp[:2] - pb[:2]))
        above = float(pp[2] - (pb[2] - hb / 2))
        tilt = tilt_deg(objs[pink]["orientation"])
        rel = released(entry) and clear_of(entry, pp, size_in(view, objs, pink))
        m = {
            "center_distance_m": dist,
            "height_above_bottom_m": above,
            "tilt_deg": tilt,
            "released": float(rel),
            "offset_x_m": float(pp[0] - pb[0]),
            "offset_y_m": float(pp[1] - pb[1]),
        }
        inside = dist < rb - gates.BOWL_RIM_MARGIN_M
        ok = inside and above > 0 and tilt < gates.BOWL_TILT_DEG and rel
        why = (
            f"pink centre {dist * 100:.1f} cm from the blue centre (rim radius {rb * 100:.1f} cm), "
            f"{above * 100:.1f} cm above the blue bottom, tilt {tilt:.0f} deg, "
            f"{'released and clear' if rel else 'still held'}"
        )
        score = (
            1.0
            if ok
            else 0.9 * closeness(dist, rb) * (1.0 if rel else 0.7) * (1.0 if tilt < gates.BOWL_TILT_DEG else 0.5)
        )
        return Judgement(ok, ("stacked: " if ok else "not stacked: ") + why, score, m)

    def correct(self, view, instruction, params, j):
        p = dict(params)
        p["dx"] -= j.metrics.get("offset_x_m", 0.0)
        p["dy"] -= j.metrics.get("offset_y_m", 0.0)
        if j.metrics.get("tilt_deg", 0.0) >= gates.BOWL_TILT_DEG:
            p["drop"] *= 0.5
            p["depth"] += 0.005  # a deeper pinch holds it steadier
        return self.clip(p)

    def verify(self, view, instruction, params):
        ok = 0.008 <= params.get("depth", 0) <= 0.03 and params.get("drop", 1) <= 0.03
        return Judgement(
            ok,
            f"pinch depth {params.get('depth', 0) * 100:.1f} cm, release "
            f"{params.get('drop', 0) * 100:.1f} cm above the rest height",
            0.7 if ok else 0.3,
        )
