"""The offline strategy for instructions like the non_toppling_push task's (a stand-in, not a VLM)."""

from __future__ import annotations

import re

import numpy as np

from simpact.errors import SimpactError
from simpact.offline import gates
from simpact.offline.plan import SceneView
from simpact.offline.strategies.base import (
    Judgement,
    OfflineTask,
    closeness,
    final_objects,
    tilt_deg,
)


# ---- non_toppling_push ----------------------------------------------------------------------------------------
class PushTask(OfflineTask):
    """Push the target forward (+x) until its centre is level with the reference row's mean x.

    Parameters: ``z_frac`` push height as a fraction of the target's height (high pushes topple it),
    ``reach`` the push length as a fraction of the distance to the row (short pushes stop short).
    """

    name = "non_toppling_push"
    pattern = re.compile(r"\bpush\b.*\bforward\b.*\balign", re.I | re.S)
    defaults = {"z_frac": 0.15, "reach": 1.0}
    ranges = {"z_frac": (0.08, 0.7), "reach": (0.85, 1.1)}

    def _objects(self, view: SceneView, instruction: str):
        m = re.search(r"push (?:the )?(.*?) forward", instruction, re.I)
        target = view.find(m.group(1) if m else "target", role="target", kind="rigid")
        refs = [n for n in view.objects if n != target and view.roles.get(n) == "reference"]
        if not refs:
            noun = re.findall(r"[a-z]+", target.lower())
            refs = [
                n
                for n in view.objects
                if n != target
                and view.objects[n].get("kind", "rigid") == "rigid"
                and any(w in n.lower() for w in noun if len(w) > 3 and w not in ("white", "black"))
            ]
        if not refs:
            raise SimpactError(
                f"the offline backend found no reference row for '{target}' among {sorted(view.objects)}; "
                "mark them with object_roles 'reference' or use a VLM backend (--vlm gemini:MODEL)"
            )
        return target, refs

    def build(self, view, instruction, p):
        target, refs = self._objects(view, instruction)
        c, size = view.pos(target), view.size(target)
        half = 0.5 * max(size[0], size[1])
        row_x = float(np.mean([view.pos(r)[0] for r in refs]))
        standoff = gates.PUSH_STANDOFF_FRAC * 2 * half
        x_start = c[0] - half - gates.FINGER_HALF_DEPTH_M - standoff
        x_goal = row_x - half - gates.FINGER_HALF_DEPTH_M  # the target's centre on the row's mean x
        x_end = x_start + p["reach"] * (x_goal - x_start)
        z_low = gates.FINGERTIP_REACH_M + gates.TABLE_CLEARANCE_M
        z_push = float(np.clip(p["z_frac"] * size[2], z_low, max(size[2] - gates.FINGER_HALF_DEPTH_M, z_low)))
        hi = view.safe_z()
        plan = view.plan(f"close the fingers and push {target} forward at {z_push * 100:.1f} cm height to the row")
        plan.grip(0.0, "closed fingers make a flat pusher")
        plan.to([plan.p[0], plan.p[1], max(hi, plan.p[2])], "clear the objects").to(
            [x_start, c[1]], "behind the target"
        )
        plan.z(z_push, "push low so friction cannot tip it").push([x_end, c[1]], "slide it level with the row")
        plan.push([x_end - standoff, c[1]], "back off").z(hi, "retract")
        return plan

    def judge(self, view, instruction, entry):
        target, refs = self._objects(view, instruction)
        objs = final_objects(entry)
        if target not in objs:
            return Judgement(False, f"{target} is missing from the rollout's final state", 0.0)
        o = objs[target]
        tilt = tilt_deg(o["orientation"])
        row = [objs[r]["position"][0] if r in objs else view.pos(r)[0] for r in refs]
        err = float(o["position"][0] - np.mean(row))
        m = {"tilt_deg": tilt, "alignment_error_m": err}
        if tilt >= gates.PUSH_TOPPLE_DEG:
            return Judgement(
                False,
                f"{target} toppled: tilt {tilt:.0f} deg >= {gates.PUSH_TOPPLE_DEG:.0f} deg "
                f"(alignment error {err * 100:+.1f} cm)",
                0.2 * closeness(err, 0.05),
                m,
            )
        if abs(err) > gates.PUSH_ALIGN_TOL_M:
            where = "short of" if err < 0 else "past"
            return Judgement(
                False,
                f"{target} stayed upright (tilt {tilt:.1f} deg) but stopped {abs(err) * 100:.1f} cm "
                f"{where} the row (tolerance {gates.PUSH_ALIGN_TOL_M * 100:.0f} cm)",
                0.3 + 0.6 * closeness(err, 0.04),
                m,
            )
        return Judgement(
            True, f"{target} upright (tilt {tilt:.1f} deg) and aligned within {abs(err) * 100:.1f} cm", 1.0, m
        )

    def correct(self, view, instruction, params, j):
        p = dict(params)
        if j.metrics.get("tilt_deg", 0.0) >= gates.PUSH_TOPPLE_DEG:
            p["z_frac"] = min(p["z_frac"] * 0.5, 0.12)
        err = j.metrics.get("alignment_error_m", 0.0)
        target, refs = self._objects(view, instruction)
        row_x = float(np.mean([view.pos(r)[0] for r in refs]))
        half = 0.5 * max(view.size(target)[:2])
        x_start = view.pos(target)[0] - half - gates.FINGER_HALF_DEPTH_M - gates.PUSH_STANDOFF_FRAC * 2 * half
        span = max(row_x - half - gates.FINGER_HALF_DEPTH_M - x_start, 0.02)
        p["reach"] = p["reach"] - err / span  # short (err < 0) -> push further
        return self.clip(p)

    def verify(self, view, instruction, params):
        ok = params.get("z_frac", 1.0) < 0.4 and abs(params.get("reach", 0.0) - 1.0) < 0.1
        return Judgement(
            ok,
            f"push height {params.get('z_frac', 0):.2f} of the height "
            f"({'below' if params.get('z_frac', 1) < 0.4 else 'above'} 0.4) and reach "
            f"{params.get('reach', 0):.2f} of the distance",
            0.8 if ok else 0.2,
        )
