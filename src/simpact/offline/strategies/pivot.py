"""The offline strategy for instructions like the pivoting task's (a stand-in, not a VLM)."""

from __future__ import annotations

import math
import re
from typing import Any

import numpy as np

from simpact.core import geometry as geo
from simpact.offline import gates
from simpact.offline.plan import Plan, opening_yaw, unit, yaw_of
from simpact.offline.strategies.base import (
    Judgement,
    OfflineTask,
    closeness,
    final_objects,
    half_extent_along,
    perp,
    released,
    size_in,
)


class PitchPlan(Plan):
    """A :class:`Plan` whose steps also carry a pitch of the TCP about the horizontal axis across ``heading``.

    Step i's absolute TCP orientation is ``Rz(heading) Ry(pitch_i)`` (pitch pi: pointing straight down, fingers
    opening across ``heading``). The optimizer's ``move`` renders it (delta roll/pitch/yaw); the sampling
    primitives cannot pitch, so their rendering keeps only the yaw (the same path with the TCP pointing down).
    """

    heading: float = 0.0
    pitches: list = None  # type: ignore[assignment]

    def pitch_to(self, xyz, pitch: float, why: str = "") -> PitchPlan:
        self.add("move", xyz, why=why)
        self.pitches.append((len(self.steps) - 1, float(pitch)))
        return self

    def optimizer_actions(self) -> list[dict[str, Any]]:
        out = super().optimizer_actions()
        pitch_at = dict(self.pitches)
        R_cur = geo.quat_to_matrix(geo.quat_multiply(geo.yaw_quat(self.start_yaw), np.array([0.0, 1.0, 0.0, 0.0])))
        for i, act in enumerate(out):
            if act["type"] != "move":
                continue
            if i in pitch_at:
                R_new = geo.rpy_to_matrix(0.0, pitch_at[i], self.heading)
                roll, pitch, yaw = geo.matrix_to_rpy(R_new @ R_cur.T)  # world-frame delta, as action2pose applies it
                act.update(delta_roll=_r(roll), delta_pitch=_r(pitch), delta_yaw=_r(yaw))
            R_cur = geo.rpy_to_matrix(act["delta_roll"], act["delta_pitch"], act["delta_yaw"]) @ R_cur
        return out


def _r(v: float) -> float:
    return round(float(v), 4)


class PivotTask(OfflineTask):
    """Stand the lying box up on its far end in front of the support, then tip its top onto the support.

    Pinch the near end across the box's width, slide the box until its far end is its thickness plus the lean's
    room from the support, carry the pinched end up a quarter circle about the far bottom edge (the optimizer's
    ``move`` pitches the gripper with the box as the lab's reference does; the sampling primitives cannot, so
    their version keeps the TCP down and lifts the box whole), release, then push the standing box's top with
    the closed jaws until it leans onto the support.

    Parameters: ``lean_deg`` the final lean from vertical (it sets the room left in front of the support),
    ``arc_deg`` the swing's end angle, ``tip_frac`` how far the top is pushed, as a fraction of the lean.
    """

    name = "pivoting"
    pattern = re.compile(r"\blean\b.*\bvertical\w*\b.*\bagainst\b", re.I | re.S)
    defaults = {"lean_deg": 9.0, "arc_deg": 90.0, "tip_frac": 0.75}
    ranges = {"lean_deg": (7.0, 11.0), "arc_deg": (86.0, 96.0), "tip_frac": (0.65, 0.85)}

    def _objects(self, view, instruction):
        m = re.search(r"make (?:the )?(.*?) lean", instruction, re.I)
        n = re.search(r"against (?:the )?(.*?)[.]?$", instruction, re.I)
        box = view.find(m.group(1) if m else "box", role="target", kind="rigid")
        sup = view.find(n.group(1) if n else "box", role="support", kind="rigid", exclude=[box])
        return box, sup

    def _frame(self, view, box, sup):
        """(near-end bottom centre (2,), unit v toward the support (2,), length, width, thickness, gap from the
        far end to the support's near face along v)."""
        c, s, yaw = view.pos(box), view.size(box), view.yaw(box)
        ax = np.array([math.cos(yaw), math.sin(yaw)]) if s[0] >= s[1] else np.array([-math.sin(yaw), math.cos(yaw)])
        to_sup = view.pos(sup)[:2] - c[:2]
        v = ax if ax @ to_sup > 0 else -ax
        length, width, thick = max(s[0], s[1]), min(s[0], s[1]), s[2]
        near = c[:2] - v * length / 2
        face = float(to_sup @ v) - half_extent_along(view.size(sup), view.yaw(sup), v)
        return near, v, length, width, thick, face - length / 2

    def build(self, view, instruction, p):
        box, sup = self._objects(view, instruction)
        near, v, L, W, T, gap0 = self._frame(view, box, sup)
        lean = math.radians(p["lean_deg"])
        gap = min(view.size(sup)[2], L) * math.tan(lean)  # the top comes to rest on the support's top edge
        shift = max(0.0, gap0 - (T + gap))
        zg = max(0.75 * T, gates.TABLE_CLEARANCE_M + 0.25 * T)  # the pads a quarter of the thickness below the top
        grasp_in = 2 * gates.FINGER_HALF_DEPTH_M  # the pads' centres one pad width in from the end
        hi = view.safe_z()
        heading = math.atan2(v[1], v[0])
        beta = math.radians(gates.PIVOT_APPROACH_DEG)
        pitch0 = math.pi / 2 + beta
        approach = np.array([v[0] * math.cos(beta), v[1] * math.cos(beta), -math.sin(beta)])

        def at(s, z):
            xy = near + v * s
            return np.array([xy[0], xy[1], z])

        base = view.plan(
            f"stand {box} up on its far end {gap * 100:.1f} cm in front of {sup} and tip it "
            f"{p['lean_deg']:.0f} deg onto it"
        )
        plan = PitchPlan(base.start_p, base.start_yaw, base.start_width, base.workspace, base.description)
        plan.heading, plan.pitches = heading, []
        plan.rotate(opening_yaw(perp(v)), "fingers across the box's width").grip(0.1, "open")
        grasp = at(grasp_in, zg)
        pre = grasp - (gates.FINGER_LENGTH_M + gates.FACE_CLEARANCE_M) * approach  # a finger length back
        plan.to([*plan.p[:2], hi]).pitch_to(
            [*pre[:2], max(hi, pre[2] + 2 * gates.FINGER_LENGTH_M)], pitch0, "above the near end, tilted along it"
        )
        plan.pitch_to(pre, pitch0, "in line with the near end").pitch_to(grasp, pitch0, "fingers around the near end")
        plan.grip(0.0, "pinch the near end")
        plan.pitch_to(at(grasp_in + shift, zg + gates.TABLE_CLEARANCE_M), pitch0, "slide it towards the support")
        pivot = L + shift  # the far bottom edge, along v from the original near end
        r0 = np.array([grasp_in + shift - pivot, zg])  # the pinch relative to the pivot in (s, z)
        n_arc = max(2, math.ceil(p["arc_deg"] / gates.PIVOT_ARC_STEP_DEG))
        for a in np.linspace(0.0, math.radians(p["arc_deg"]), n_arc + 1)[1:]:
            s_ = r0[0] * math.cos(a) + r0[1] * math.sin(a)
            z_ = -r0[0] * math.sin(a) + r0[1] * math.cos(a)
            plan.pitch_to(at(pivot + s_, z_), pitch0 + a, f"swing the near end up ({math.degrees(a):.0f} deg)")
        top = plan.p.copy()
        plan.release("let the box stand on its far end")
        plan.pitch_to(top + [0, 0, gates.FINGER_LENGTH_M], pitch0 + math.radians(p["arc_deg"]), "lift off its top")
        z_push = L - 2 * gates.FINGER_HALF_DEPTH_M  # the whole jaw face on the box, just below its top
        # Past its foot's edge (atan(T / L)) the box falls onto the support instead of standing back up.
        tip = max(p["tip_frac"] * lean, math.atan(T / L) + math.radians(1.5))
        tip_s = pivot + z_push * math.tan(tip) - gates.FINGER_HALF_DEPTH_M
        plan.grip(0.0, "closed jaws as a pusher (their 2 cm side ahead)")
        behind = pivot - T - gates.FINGER_HALF_DEPTH_M - gates.FACE_CLEARANCE_M  # jaws a clearance off its near face
        plan.pitch_to(
            at(behind, L + gates.FINGER_LENGTH_M + 0.01), math.pi, "behind the standing box's top, pointing down"
        )
        plan.pitch_to(at(behind, z_push), math.pi, "just below its top")
        plan.pitch_to(at(tip_s, z_push), math.pi, "tip its top onto the support")
        plan.pitch_to(at(behind, z_push), math.pi, "back off").z(hi, "retract").release("open")
        return plan

    def judge(self, view, instruction, entry):
        box, sup = self._objects(view, instruction)
        objs = final_objects(entry)
        if box not in objs:
            return Judgement(False, f"{box} is missing from the final state", 0.0)
        size = size_in(view, objs, box)
        R = geo.quat_to_matrix(np.asarray(objs[box]["orientation"], float))
        long_axis = R[:, int(np.argmax(size))]
        from_vertical = float(np.degrees(np.arccos(min(1.0, abs(long_axis[2])))))
        pb = np.asarray(objs[box]["position"], float)
        ps = np.asarray(objs[sup]["position"] if sup in objs else view.pos(sup), float)
        ys = yaw_of(objs[sup]["orientation"]) if sup in objs and "orientation" in objs[sup] else view.yaw(sup)
        v = unit(ps[:2] - pb[:2])
        corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * size / 2 @ R.T + pb
        face = float((ps[:2] - pb[:2]) @ v) - half_extent_along(size_in(view, objs, sup), ys, v)
        gap = max(face - float(np.max((corners[:, :2] - pb[:2]) @ v)), 0.0)
        foot = float(corners[:, 2].min())
        rel = released(entry)
        m = {"from_vertical_deg": from_vertical, "gap_m": gap, "foot_z_m": foot, "released": float(rel)}
        upright = from_vertical <= gates.PIVOT_VERTICAL_DEG
        leaning = gap <= gates.PIVOT_SUPPORT_GAP_M
        ok = upright and leaning and foot <= gates.PIVOT_FOOT_Z_M and rel
        why = (
            f"long axis {from_vertical:.0f} deg from vertical (needs <= {gates.PIVOT_VERTICAL_DEG:.0f}), "
            f"{gap * 100:.1f} cm from {sup} (needs <= {gates.PIVOT_SUPPORT_GAP_M * 100:.1f}), foot "
            f"{foot * 100:.1f} cm above the table, {'released' if rel else 'still held'}"
        )
        score = (
            1.0
            if ok
            else 0.9
            * closeness(max(from_vertical - gates.PIVOT_VERTICAL_DEG, 0.0), 20.0)
            * closeness(gap, 0.02)
            * (1.0 if rel else 0.7)
        )
        return Judgement(ok, ("leaning vertically: " if ok else "not pivoted: ") + why, score, m)

    def correct(self, view, instruction, params, j):
        p = dict(params)
        fv, gap = j.metrics.get("from_vertical_deg", 90.0), j.metrics.get("gap_m", 0.0)
        if fv > 45.0:  # never stood up: swing further
            p["arc_deg"] += 4.0
        elif fv > gates.PIVOT_VERTICAL_DEG:  # leans too far: leave less room in front of the support
            p["lean_deg"] -= min(fv - gates.PIVOT_VERTICAL_DEG + 1.0, 4.0)
        elif gap > gates.PIVOT_SUPPORT_GAP_M:  # stands free: push its top further over
            p["tip_frac"] += 0.15
        return self.clip(p)
