"""The seven lab tasks as instruction patterns, each with parameterized plans, a measured gate and a local search.

Each task's plan is a function of a few named parameters (``params``); proposals state them in their
description as ``(params: k=v, ...)`` so that the optimizer can read back what it tried and move the parameter
the measured error points to. Gate constants live in :mod:`simpact.vlm.offline.gates`.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from simpact.core import geometry as geo
from simpact.errors import SimpactError
from simpact.vlm.offline import gates
from simpact.vlm.offline.plan import Plan, SceneView, opening_yaw, unit, yaw_of

_PARAMS_RE = re.compile(r"\(params: ([^)]*)\)")


@dataclass(frozen=True)
class Judgement:
    success: bool
    reasoning: str
    score: float  # closeness to success in [0, 1]; 1.0 only on success
    metrics: Mapping[str, float] = field(default_factory=dict)


def params_text(params: Mapping[str, float]) -> str:
    return "(params: " + ", ".join(f"{k}={v:.4f}" for k, v in params.items()) + ")"


def read_params(description: str) -> dict[str, float]:
    m = _PARAMS_RE.search(description or "")
    if not m:
        return {}
    out = {}
    for kv in m.group(1).split(","):
        k, _, v = kv.strip().partition("=")
        try:
            out[k] = float(v)
        except ValueError:
            continue
    return out


def final_objects(entry: Mapping[str, Any]) -> Mapping[str, Any]:
    snaps = entry["context"].get("snapshots") or []
    return (snaps[-1] if snaps else entry.get("initial") or {}).get("objects", {})


def final_gripper(entry: Mapping[str, Any]) -> Mapping[str, Any]:
    snaps = entry["context"].get("snapshots") or []
    return (snaps[-1] if snaps else entry.get("initial") or {}).get("gripper", {})


def tilt_deg(q_wxyz) -> float:
    return float(np.degrees(geo.tilt_angle(np.asarray(q_wxyz, float))))


def _closeness(err: float, scale: float) -> float:
    """1 at zero error, 0.5 at ``scale``, falling towards 0."""
    return float(1.0 / (1.0 + (abs(err) / scale) ** 2))


class OfflineTask:
    name: str
    pattern: re.Pattern
    defaults: dict[str, float]
    ranges: dict[str, tuple[float, float]]  # sampling ranges of each parameter

    def build(self, view: SceneView, instruction: str, params: Mapping[str, float]) -> Plan:
        raise NotImplementedError

    def judge(self, view: SceneView, instruction: str, entry: Mapping[str, Any]) -> Judgement:
        raise NotImplementedError

    def correct(self, view: SceneView, instruction: str, params: dict[str, float], j: Judgement) -> dict[str, float]:
        """New parameters from the best rollout's parameters and its measured error."""
        raise NotImplementedError

    def verify(self, view: SceneView, instruction: str, params: Mapping[str, float]) -> Judgement:
        """A judgement without simulation: are the parameters inside the range known to work?"""
        return Judgement(True, f"{self.name}: parameters look plausible {params_text(params)}", 0.5)

    # Shared.
    def sample(self, view: SceneView, instruction: str, rng: np.random.Generator, n: int) -> list[Plan]:
        plans = []
        for _ in range(n):
            p = {k: float(rng.uniform(*self.ranges[k])) if k in self.ranges else v for k, v in self.defaults.items()}
            plans.append(self._plan(view, instruction, p))
        return plans

    def _plan(self, view: SceneView, instruction: str, p: Mapping[str, float]) -> Plan:
        plan = self.build(view, instruction, p)
        plan.description = f"{plan.description} {params_text(p)}"
        return plan

    def clip(self, p: dict[str, float]) -> dict[str, float]:
        wide = {k: (lo - 0.5 * (hi - lo), hi + 0.5 * (hi - lo)) for k, (lo, hi) in self.ranges.items()}
        return {k: float(np.clip(v, *wide[k])) if k in wide else v for k, v in p.items()}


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
            refs = [n for n in view.objects if n != target and view.objects[n].get("kind", "rigid") == "rigid"
                    and any(w in n.lower() for w in noun if len(w) > 3 and w not in ("white", "black"))]
        if not refs:
            raise SimpactError(f"the offline backend found no reference row for '{target}' among {sorted(view.objects)}; "
                               "mark them with object_roles 'reference' or use a VLM backend (--vlm gemini:MODEL)")
        return target, refs

    def build(self, view, instruction, p):
        target, refs = self._objects(view, instruction)
        c, size = view.pos(target), view.size(target)
        half = 0.5 * max(size[0], size[1])
        row_x = float(np.mean([view.pos(r)[0] for r in refs]))
        x_start = c[0] - half - gates.FINGER_HALF_DEPTH_M - 0.03
        x_goal = row_x - half - gates.FINGER_HALF_DEPTH_M
        x_end = x_start + p["reach"] * (x_goal - x_start)
        z_push = float(np.clip(p["z_frac"] * size[2], 0.012, size[2] - 0.01))
        hi = view.safe_z()
        plan = view.plan(f"close the fingers and push {target} forward at {z_push * 100:.1f} cm height to the row")
        plan.grip(0.0, "closed fingers make a flat pusher")
        plan.to([plan.p[0], plan.p[1], max(hi, plan.p[2])], "clear the objects").to([x_start, c[1]], "behind the target")
        plan.z(z_push, "push low so friction cannot tip it").push([x_end, c[1]], "slide it level with the row")
        plan.push([x_end - 0.05, c[1]], "back off").z(hi, "retract")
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
            return Judgement(False, f"{target} toppled: tilt {tilt:.0f} deg >= {gates.PUSH_TOPPLE_DEG:.0f} deg "
                             f"(alignment error {err * 100:+.1f} cm)", 0.2 * _closeness(err, 0.05), m)
        if abs(err) > gates.PUSH_ALIGN_TOL_M:
            where = "short of" if err < 0 else "past"
            return Judgement(False, f"{target} stayed upright (tilt {tilt:.1f} deg) but stopped {abs(err) * 100:.1f} cm "
                             f"{where} the row (tolerance {gates.PUSH_ALIGN_TOL_M * 100:.0f} cm)",
                             0.3 + 0.6 * _closeness(err, 0.04), m)
        return Judgement(True, f"{target} upright (tilt {tilt:.1f} deg) and aligned within {abs(err) * 100:.1f} cm", 1.0, m)

    def correct(self, view, instruction, params, j):
        p = dict(params)
        if j.metrics.get("tilt_deg", 0.0) >= gates.PUSH_TOPPLE_DEG:
            p["z_frac"] = min(p["z_frac"] * 0.5, 0.12)
        err = j.metrics.get("alignment_error_m", 0.0)
        target, refs = self._objects(view, instruction)
        row_x = float(np.mean([view.pos(r)[0] for r in refs]))
        x_start = view.pos(target)[0] - 0.5 * max(view.size(target)[:2]) - gates.FINGER_HALF_DEPTH_M - 0.03
        span = max(row_x - 0.5 * max(view.size(target)[:2]) - gates.FINGER_HALF_DEPTH_M - x_start, 0.02)
        p["reach"] = p["reach"] - err / span  # short (err < 0) -> push further
        return self.clip(p)

    def verify(self, view, instruction, params):
        ok = params.get("z_frac", 1.0) < 0.4 and abs(params.get("reach", 0.0) - 1.0) < 0.1
        return Judgement(ok, f"push height {params.get('z_frac', 0):.2f} of the height "
                         f"({'below' if params.get('z_frac', 1) < 0.4 else 'above'} 0.4) and reach "
                         f"{params.get('reach', 0):.2f} of the distance", 0.8 if ok else 0.2)


def _released(entry, min_width=gates.RELEASED_WIDTH_M) -> bool:
    return float(final_gripper(entry).get("width", 0.0)) >= min_width


def _perp(u) -> np.ndarray:
    return np.array([-u[1], u[0]])


def _sign(x: float) -> float:
    return 1.0 if x >= 0 else -1.0


# ---- bowl_stacking ----------------------------------------------------------------------------------------------
class BowlTask(OfflineTask):
    """Pinch the pink bowl's wall at its edge (fingers straddling the wall), carry it over the blue bowl, lower, release.

    Parameters: ``depth`` how far below the rim the fingers close, ``drop`` the release height above a resting
    stack, ``side`` which edge (sign), ``dx``/``dy`` a correction of the placement.
    """

    name = "bowl_stacking"
    pattern = re.compile(r"\bgrasp\b.*\bbowl\b.*\bstack", re.I | re.S)
    defaults = {"depth": 0.015, "drop": 0.01, "side": 1.0, "dx": 0.0, "dy": 0.0}
    ranges = {"depth": (0.008, 0.03), "drop": (0.0, 0.04), "side": (-1.0, 1.0)}
    WALL_M = 0.006  # assumed wall thickness (not in the scene context)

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
        s = _sign(p["side"])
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
        rb, hb = view.size(blue)[0] / 2, view.size(blue)[2]
        dist = float(np.linalg.norm(pp[:2] - pb[:2]))
        above = float(pp[2] - (pb[2] - hb / 2))
        tilt = tilt_deg(objs[pink]["orientation"])
        rel = _released(entry)
        m = {"center_distance_m": dist, "height_above_bottom_m": above, "tilt_deg": tilt, "released": float(rel),
             "offset_x_m": float(pp[0] - pb[0]), "offset_y_m": float(pp[1] - pb[1])}
        inside = dist < rb - gates.BOWL_RIM_MARGIN_M
        ok = inside and above > 0 and tilt < gates.BOWL_TILT_DEG and rel
        why = (f"pink centre {dist * 100:.1f} cm from the blue centre (rim radius {rb * 100:.1f} cm), "
               f"{above * 100:.1f} cm above the blue bottom, tilt {tilt:.0f} deg, {'released' if rel else 'still held'}")
        score = 1.0 if ok else 0.9 * _closeness(dist, rb) * (1.0 if rel else 0.7) * (1.0 if tilt < gates.BOWL_TILT_DEG else 0.5)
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
        return Judgement(ok, f"pinch depth {params.get('depth', 0) * 100:.1f} cm, release "
                         f"{params.get('drop', 0) * 100:.1f} cm above the rest height", 0.7 if ok else 0.3)


# ---- pivoting ---------------------------------------------------------------------------------------------------
def _half_extent_along(size, yaw: float, direction) -> float:
    """Half the footprint's extent of a box (``size``, ``yaw``) along the table direction ``direction``."""
    d = unit(np.asarray(direction, float)[:2])
    ax, ay = np.array([math.cos(yaw), math.sin(yaw)]), np.array([-math.sin(yaw), math.cos(yaw)])
    return float(size[0] / 2 * abs(d @ ax) + size[1] / 2 * abs(d @ ay))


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
    GRASP_IN_M = 0.015  # the pinch this far in from the near end, 5 mm below its top face
    GRASP_BELOW_TOP_M = 0.005
    APPROACH_DEG = 30.0  # the pinch approaches along the box, this far below horizontal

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
        face = float(to_sup @ v) - _half_extent_along(view.size(sup), view.yaw(sup), v)
        return near, v, length, width, thick, face - length / 2

    def build(self, view, instruction, p):
        box, sup = self._objects(view, instruction)
        near, v, L, W, T, gap0 = self._frame(view, box, sup)
        lean = math.radians(p["lean_deg"])
        gap = min(view.size(sup)[2], L) * math.tan(lean)  # the top comes to rest on the support's top edge
        shift = max(0.0, gap0 - (T + gap))
        zg = max(T - self.GRASP_BELOW_TOP_M, 0.008)
        hi = view.safe_z()
        heading = math.atan2(v[1], v[0])
        beta = math.radians(self.APPROACH_DEG)
        pitch0 = math.pi / 2 + beta
        approach = np.array([v[0] * math.cos(beta), v[1] * math.cos(beta), -math.sin(beta)])

        def at(s, z):
            xy = near + v * s
            return np.array([xy[0], xy[1], z])

        base = view.plan(f"stand {box} up on its far end {gap * 100:.1f} cm in front of {sup} and tip it "
                         f"{p['lean_deg']:.0f} deg onto it")
        plan = PitchPlan(base.start_p, base.start_yaw, base.start_width, base.workspace, base.description)
        plan.heading, plan.pitches = heading, []
        plan.rotate(opening_yaw(_perp(v)), "fingers across the box's width").grip(0.1, "open")
        grasp = at(self.GRASP_IN_M, zg)
        pre = grasp - 0.06 * approach
        plan.to([*plan.p[:2], hi]).pitch_to([*pre[:2], pre[2] + 0.12], pitch0, "above the near end, tilted along it")
        plan.pitch_to(pre, pitch0, "in line with the near end").pitch_to(grasp, pitch0, "fingers around the near end")
        plan.grip(0.0, "pinch the near end")
        plan.pitch_to(at(self.GRASP_IN_M + shift, zg + 0.002), pitch0, "slide it towards the support")
        pivot = L + shift  # the far bottom edge, along v from the original near end
        r0 = np.array([self.GRASP_IN_M + shift - pivot, zg])  # the pinch relative to the pivot in (s, z)
        for a in np.linspace(0.0, math.radians(p["arc_deg"]), 11)[1:]:
            s_ = r0[0] * math.cos(a) + r0[1] * math.sin(a)
            z_ = -r0[0] * math.sin(a) + r0[1] * math.cos(a)
            plan.pitch_to(at(pivot + s_, z_), pitch0 + a, f"swing the near end up ({math.degrees(a):.0f} deg)")
        top = plan.p.copy()
        plan.release("let the box stand on its far end")
        plan.pitch_to(top + [0, 0, 0.04], pitch0 + math.radians(p["arc_deg"]), "lift off its top")
        z_push = L - 0.015
        # Past its foot's edge (atan(T / L)) the box falls onto the support instead of standing back up.
        tip = max(p["tip_frac"] * lean, math.atan(T / L) + math.radians(1.5))
        tip_s = pivot + z_push * math.tan(tip) - gates.FINGER_HALF_DEPTH_M
        plan.grip(0.0, "closed jaws as a pusher (their 2 cm side ahead)")
        plan.pitch_to(at(pivot - 0.035, L + 0.05), math.pi, "behind the standing box's top, pointing down")
        plan.pitch_to(at(pivot - 0.035, z_push), math.pi, "just below its top")
        plan.pitch_to(at(tip_s, z_push), math.pi, "tip its top onto the support")
        plan.pitch_to(at(pivot - 0.04, z_push), math.pi, "back off").z(hi, "retract").release("open")
        return plan

    def judge(self, view, instruction, entry):
        box, sup = self._objects(view, instruction)
        objs = final_objects(entry)
        if box not in objs:
            return Judgement(False, f"{box} is missing from the final state", 0.0)
        size = view.size(box)
        R = geo.quat_to_matrix(np.asarray(objs[box]["orientation"], float))
        long_axis = R[:, int(np.argmax(size))]
        from_vertical = float(np.degrees(np.arccos(min(1.0, abs(long_axis[2])))))
        pb = np.asarray(objs[box]["position"], float)
        ps = np.asarray(objs[sup]["position"] if sup in objs else view.pos(sup), float)
        ys = yaw_of(objs[sup]["orientation"]) if sup in objs and "orientation" in objs[sup] else view.yaw(sup)
        v = unit(ps[:2] - pb[:2])
        corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * size / 2 @ R.T + pb
        face = float((ps[:2] - pb[:2]) @ v) - _half_extent_along(view.size(sup), ys, v)
        gap = max(face - float(np.max((corners[:, :2] - pb[:2]) @ v)), 0.0)
        foot = float(corners[:, 2].min())
        rel = _released(entry)
        m = {"from_vertical_deg": from_vertical, "gap_m": gap, "foot_z_m": foot, "released": float(rel)}
        upright = from_vertical <= gates.PIVOT_VERTICAL_DEG
        leaning = gap <= gates.PIVOT_SUPPORT_GAP_M
        ok = upright and leaning and foot <= gates.PIVOT_FOOT_Z_M and rel
        why = (f"long axis {from_vertical:.0f} deg from vertical (needs <= {gates.PIVOT_VERTICAL_DEG:.0f}), "
               f"{gap * 100:.1f} cm from {sup} (needs <= {gates.PIVOT_SUPPORT_GAP_M * 100:.1f}), foot "
               f"{foot * 100:.1f} cm above the table, {'released' if rel else 'still held'}")
        score = 1.0 if ok else 0.9 * _closeness(max(from_vertical - gates.PIVOT_VERTICAL_DEG, 0.0), 20.0) * \
            _closeness(gap, 0.02) * (1.0 if rel else 0.7)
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


def _the_deformable(view, words: str, what: str) -> str:
    """The scene's only deformable object, or the one whose name matches ``words`` when there are several."""
    names = [n for n, o in view.objects.items() if o.get("kind") == "deformable"]
    if not names:
        raise SimpactError(f"the offline backend found no deformable {what} in the scene context")
    return view.find(words, role="target", kind="deformable") if len(names) > 1 else names[0]


class RopeTask(OfflineTask):
    """Drag the rope's free end round a corner to the fixed end's side: a U of opening ``ratio`` (width / depth).

    Parameters: ``ratio`` the U's intended width over depth, ``side`` which side of the rope (sign).
    """

    name = "shape_rope"
    pattern = re.compile(r"\brope\b.*\bU\s*shape", re.I | re.S)
    defaults = {"ratio": 1.0, "side": 1.0}
    ranges = {"ratio": (0.8, 1.5), "side": (-1.0, 1.0)}  # measured: a planned ratio under 0.8 can fold to < 0.5

    def _rope(self, view):
        return _the_deformable(view, "rope", "rope")

    def build(self, view, instruction, p):
        rope = self._rope(view)
        o = view.objects[rope]
        line = _rope_line(o)
        ends = np.asarray(o.get("ends") or [line[0], line[-1]], float)
        k = _free_end(view, rope, ends)
        free, fixed = ends[k], ends[1 - k]
        L = float(np.sum(np.linalg.norm(np.diff(line[:, :2], axis=0), axis=1)))
        u = unit(free[:2] - fixed[:2])
        n = _perp(u) * _sign(p["side"])
        d = L / (2.0 + p["ratio"] * (math.pi / 2 - 1.0))
        w = p["ratio"] * d
        hi = view.safe_z()
        z_grab = max(float(free[2]), 0.008)
        plan = view.plan(f"grab the free end of {rope} and lay it round to a U {w * 100:.0f} cm wide, {d * 100:.0f} cm deep")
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
        ok = bool(m["is_u"]) and _released(entry, 0.02)
        log_err = 0.0 if lo <= r <= hi else min(abs(math.log(max(r, 1e-6) / lo)), abs(math.log(max(r, 1e-6) / hi))) \
            if math.isfinite(r) else 5.0
        why = f"opening ratio {r:.2f} (needs {lo}-{hi}), {'one side of the chord' if m['same_side'] else 'crosses the chord'}"
        return Judgement(ok, ("U shape: " if ok else "not a U: ") + why,
                         1.0 if ok else 0.9 * _closeness(log_err, 0.5) * (1.0 if m["same_side"] else 0.6),
                         {"ratio": r if math.isfinite(r) else 1e6, "same_side": float(m["same_side"])})

    def correct(self, view, instruction, params, j):
        p = dict(params)
        r = j.metrics.get("ratio", 1.0)
        if r > 2.0:
            p["ratio"] *= (1.2 / r) ** 0.5  # too shallow: deepen the U (narrower opening)
        elif r < 0.5:
            p["ratio"] *= (0.8 / max(r, 0.05)) ** 0.5  # too deep and narrow: widen it
        return self.clip(p)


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
        return _the_deformable(view, "dough play doh", "dough")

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
        plan = view.plan(f"squeeze {dough} across its long side ({long_ * 100:.1f} cm) to {first * 100:.1f} cm, "
                         f"then across the other side")
        plan.rotate(opening_yaw([math.cos(a), math.sin(a)]), "close the paddles along the long side").release("open wide")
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
        why = f"footprint {s[0] * 100:.1f} x {s[1] * 100:.1f} cm, side ratio {ratio:.2f} (needs <= {gates.DOUGH_MAX_SIDE_RATIO})"
        return Judgement(ok, ("square enough: " if ok else "not square: ") + why,
                         1.0 if ok else 0.9 * _closeness(ratio - 1.0, 0.5), {"side_ratio": ratio, "same_axis": float(same_axis)})

    def correct(self, view, instruction, params, j):
        p = dict(params)
        r = j.metrics.get("side_ratio", 1.0)
        if r > gates.DOUGH_MAX_SIDE_RATIO:
            # still long along the original axis: the first squeeze was too weak; long across it: the second was.
            k = "close" if j.metrics.get("same_axis", 1.0) else "second"
            p[k] *= (1.0 / r) ** 0.5
        return self.clip(p)


# ---- sweeping ---------------------------------------------------------------------------------------------------
def _inside_footprint(points, centre, size, yaw, margin=0.0) -> np.ndarray:
    d = np.asarray(points, float)[:, :2] - np.asarray(centre, float)[:2]
    c, s = math.cos(yaw), math.sin(yaw)
    local = d @ np.array([[c, -s], [s, c]])
    return np.all(np.abs(local) <= np.asarray(size, float)[:2] / 2 - margin, axis=1)


class SweepTask(OfflineTask):
    """Sweep the beans into the box as with a broom: the closed paddle just above the table, strokes along the
    box's axis (from its open side to its back wall) up the entry ramp and deep into it, backing off before each
    lift (lifting out of a jammed heap flings beans). First a centre stroke from behind the pile; then one stroke
    down each flank that converges on the mouth's corner along a funnel (a dustpan's flared wings, or simply the
    beans that spilled past the paddle's ends and gather at the corners), the paddle's outer end just inside the
    side wall once in the box; last a longer centre stroke for the stragglers. Only the beans outside the box
    footprint are swept (a replan after a partial sweep goes for what is left).

    Parameters: ``reach`` how far past the box centre each stroke ends (fraction of the box's half depth less
    the back wall), ``spread`` the flank strokes' outward offset as a fraction of the funnel's width, ``z`` the
    TCP height of the strokes (the paddle reaches 1 cm below the TCP).
    """

    name = "sweeping"
    pattern = re.compile(r"\bsweep\b.*\binto\b.*\bbox\b", re.I | re.S)
    defaults = {"reach": 0.7, "spread": 1.0, "z": gates.SWEEP_Z_M}
    ranges = {"reach": (0.65, 0.75), "spread": (0.95, 1.0), "z": (gates.SWEEP_Z_M - 0.0002, gates.SWEEP_Z_M + 0.0002)}

    def sample(self, view, instruction, rng, n):
        """The nominal plan first, then perturbations: the MPM proxy cannot resolve single beans, so every
        variant usually passes its gate, and the first of equals (the nominal one) is what gets refined."""
        first = [self._plan(view, instruction, dict(self.defaults))] if n > 0 else []
        return first + super().sample(view, instruction, rng, n - len(first))

    def clip(self, p):
        """Height and spread stay inside their ranges: a paddle 0.5 mm higher or wider measurably loses beans
        in the lab (the paddle rides over flat beans; a wider flank hits the funnel's wing)."""
        out = super().clip(p)
        for k in ("z", "spread"):
            out[k] = float(np.clip(out[k], *self.ranges[k]))
        return out

    def _objects(self, view, instruction):
        beans = [n for n, o in view.objects.items() if o.get("kind") == "deformable"]
        if not beans:
            raise SimpactError("the offline backend found no granular deformable (beans) in the scene context")
        n = re.search(r"into (?:the )?(.*?box)", instruction, re.I)
        box = view.find(n.group(1) if n else "box", role="support", kind="rigid")
        return beans[0], box

    @staticmethod
    def _box_frame(view, box, toward_xy):
        """(centre xy, u, q, half length along u, half width along q): u is the box axis that points most nearly
        along ``toward_xy`` (from the beans to the box: into the open side, to the back wall), q across it."""
        cb = view.pos(box)[:2]
        sx, sy = view.size(box)[:2]
        a = view.yaw(box)
        axes = [(np.array([math.cos(a), math.sin(a)]), 0.5 * sx, 0.5 * sy),
                (np.array([-math.sin(a), math.cos(a)]), 0.5 * sy, 0.5 * sx)]
        d = unit(toward_xy)
        u, half_len, half_w = max(axes, key=lambda ax: abs(float(ax[0] @ d)))
        u = u if u @ d >= 0 else -u
        return cb, u, _perp(u), half_len, half_w

    def build(self, view, instruction, p):
        beans, box = self._objects(view, instruction)
        K = np.asarray(view.objects[beans]["keypoints"], float)
        out = ~_inside_footprint(K, view.pos(box), view.size(box), view.yaw(box))
        K = K[out] if out.any() else K  # after a partial sweep: only what is still outside
        cb0 = view.pos(box)[:2]
        cb, u, q, half_len, half_w = self._box_frame(view, box, cb0 - K[:, :2].mean(0))
        along = (K[:, :2] - cb) @ u  # < 0: in front of the box
        lat = (K[:, :2] - cb) @ q
        W = gates.SWEEP_WALL_M
        half = gates.SWEEP_PADDLE_HALF_M + gates.SWEEP_WALL_CLEAR_M  # paddle half width plus clearance
        lat_max = max(half_w - W - half, 0.0)
        spread = min(p["spread"], 1.0)  # wider runs the paddle into the funnel's wings
        hi, z, up = view.safe_z(), p["z"], gates.SWEEP_FLOOR_STEP_M
        foot_a = -half_len - gates.SWEEP_RAMP_M - gates.FINGER_HALF_DEPTH_M  # the paddle's face at the ramp's foot
        lip_a = -half_len - 0.004  # on the floor just inside the mouth
        deep_a = p["reach"] * (half_len - W - 0.025)
        tip_a = -half_len - gates.SWEEP_FUNNEL_M
        tan_f = math.tan(math.radians(gates.SWEEP_FUNNEL_DEG))

        def inner(a):  # the funnel's inner line (box frame lateral), 0 at or past the mouth
            return half_w - W + max(-half_len - a, 0.0) * tan_f

        def xy(a, b):  # box frame (along u, across along q) to world xy
            return cb + a * u + b * q

        a0 = float(along.min()) - 0.03
        l0 = float(np.clip(np.median(lat), -lat_max, lat_max))
        plan = view.plan(f"sweep {beans} into {box}: centre, both flanks along the funnel, centre again")
        plan.rotate(opening_yaw(u), "paddle face normal along the stroke").grip(0.0, "closed paddle as a broom")
        plan.to([*plan.p[:2], hi])

        def stroke(points, why):
            """points: (along, lateral, on the floor) in the box frame; the first is where the paddle goes down."""
            (sa, sb, _), rest = points[0], points[1:]
            plan.to(xy(sa, sb), "behind the beans").z(z + 0.04).z(z, "paddle just above the table")
            for a, b, floor in rest:
                tz = z + (up if floor else 0.0)
                plan.push(xy(a, b), why) if abs(tz - plan.p[2]) < 1e-9 else plan.to([*xy(a, b), tz], why)
            ea, el, floor = points[-1]
            pa, pl = points[-2][:2]
            d = unit(np.array([ea - pa, el - pl]))
            plan.to([*xy(ea - 0.01 * d[0], el - 0.01 * d[1]), z + (up if floor else 0.0)], "back off before lifting")
            plan.z(z + 0.05 + (up if floor else 0.0), "lift")

        into = [(foot_a, l0, False), (lip_a, l0, True), (deep_a, l0, True)]
        stroke([(a0, l0, False), *into], "centre stroke up the ramp deep into the box")
        for sgn in (1.0, -1.0):
            def wide(a, sgn=sgn):
                return sgn * (lat_max + spread * (inner(a) - (half_w - W)))

            pts = [(min(a0 + 0.01, tip_a - 0.03), wide(tip_a - 0.02), False), (tip_a - 0.02, wide(tip_a - 0.02), False)]
            pts += [(a, wide(a + 0.008), floor) for a, floor in ((foot_a, False), (lip_a, True), (deep_a, True))]
            stroke(pts, "flank stroke along the funnel into the mouth's corner")
        stroke([(a0 - 0.02, l0, False), *into], "a longer centre stroke for the stragglers")
        plan.z(hi, "retract")
        return plan

    def judge(self, view, instruction, entry):
        beans, box = self._objects(view, instruction)
        objs = final_objects(entry)
        if beans not in objs:
            return Judgement(False, "the beans are missing from the final state", 0.0)
        ob = objs.get(box, {})
        pos = ob.get("position", view.pos(box))
        yaw = yaw_of(ob["orientation"]) if "orientation" in ob else view.yaw(box)
        K = np.asarray(objs[beans]["keypoints"], float)
        frac = float(np.mean(_inside_footprint(K, pos, view.size(box), yaw))) if len(K) else 0.0
        ok = frac >= gates.SWEEP_MIN_FRACTION
        return Judgement(ok, f"{frac * 100:.0f} % of the bean keypoints inside the box footprint "
                         f"(needs {gates.SWEEP_MIN_FRACTION * 100:.0f} %)", 1.0 if ok else 0.95 * frac, {"fraction": frac})

    def correct(self, view, instruction, params, j):
        p = dict(params)
        if not j.success:  # beans left outside: strokes that end deeper in the box keep more of them in
            p["reach"] = min(p["reach"] + 0.1, self.ranges["reach"][1])
        return self.clip(p)


# ---- avoid_obstacle ---------------------------------------------------------------------------------------------
def image_direction(view: SceneView, right: float, down: float) -> np.ndarray:
    """The table-plane direction of an image direction (right, down), from ``scene['camera']['T_world_cam']``."""
    cam = view.raw.get("camera")
    if not cam or "T_world_cam" not in cam:
        raise SimpactError(
            "the offline backend needs the camera to know where the image's bottom-right is: put "
            "scene['camera'] = {'T_world_cam': 4x4 camera-to-world (OpenCV axes: x right, y down, z forward)} "
            "in the scene context, or use a VLM backend (--vlm gemini:MODEL)"
        )
    R = np.asarray(cam["T_world_cam"], float)[:3, :3]
    return unit(right * R[:2, 0] + down * R[:2, 1])


def image_table_point(view: SceneView, u_px: float, v_px: float) -> np.ndarray:
    """The table point (z = table_z) seen at pixel (u, v) of the scene's camera (``T_world_cam``, ``intrinsics``)."""
    cam = view.raw.get("camera") or {}
    K = cam.get("intrinsics")
    if "T_world_cam" not in cam or not K:
        image_direction(view, 1.0, 1.0)  # raises the error that names the field
        raise SimpactError("the offline backend needs scene['camera']['intrinsics'] (fx, fy, cx, cy, width, height)")
    T = np.asarray(cam["T_world_cam"], float)
    ray = T[:3, :3] @ np.array([(u_px - K["cx"]) / K["fx"], (v_px - K["cy"]) / K["fy"], 1.0])
    z0 = float(view.raw.get("table_z", 0.0))
    return T[:3, 3] + (z0 - T[2, 3]) / ray[2] * ray


def image_pixel(view: SceneView, point) -> tuple[float, float]:
    cam = view.raw["camera"]
    K = cam["intrinsics"]
    T = np.asarray(cam["T_world_cam"], float)
    pc = T[:3, :3].T @ (np.asarray(point, float) - T[:3, 3])
    return float(K["fx"] * pc[0] / pc[2] + K["cx"]), float(K["fy"] * pc[1] / pc[2] + K["cy"])


class AvoidTask(OfflineTask):
    """Push the bottle round the obstacle to the image's bottom-right quadrant in three straight pushes (a U):
    sideways off the straight line, along it past the obstacle, back onto the quadrant's centre; the jaws cradle
    the bottle low and lift over everything between pushes. The U's offset clears the obstacle by the palm's
    half-width too (the palm spans the push line), and opens away from the camera.

    Parameters: ``clear`` the extra clearance of the U's offset, ``over`` how far along the goal is overshot
    (fraction of the bottle radius), ``side`` which side (sign; +1 away from the camera).
    """

    name = "avoid_obstacle"
    pattern = re.compile(r"\bpush\b.*\baround\b.*\bbottom[- ]right", re.I | re.S)
    defaults = {"clear": 0.02, "over": 0.0, "side": 1.0}
    ranges = {"clear": (0.01, 0.035), "over": (-0.5, 0.5), "side": (0.2, 1.0)}
    CRADLE_W_M = 0.04  # jaw opening while pushing: the bottle sits between the fingertips
    PUSH_Z_M = 0.02
    PALM_HALF_M = 0.1

    def _objects(self, view, instruction):
        m = re.search(r"push (?:the )?(.*?) around", instruction, re.I)
        n = re.search(r"around (?:the )?(.*?) to", instruction, re.I)
        tgt = view.find(m.group(1) if m else "bottle", role="target", kind="rigid")
        obs = view.find(n.group(1) if n else "box", role="obstacle", kind="rigid", exclude=[tgt])
        return tgt, obs

    def _region(self, view):
        """(u range, v range) of the image's bottom-right quadrant, inset from the centre lines and the border."""
        K = view.raw["camera"]["intrinsics"]
        w, h = float(K["width"]), float(K["height"])
        m = gates.AVOID_INSET_PX
        return (w / 2 + m, w - m), (h / 2 + m, h - m)

    def _route(self, view, instruction, p):
        tgt, obs = self._objects(view, instruction)
        K = view.raw.get("camera", {}).get("intrinsics") or {}
        goal = image_table_point(view, 0.75 * float(K.get("width", 640)), 0.75 * float(K.get("height", 480)))[:2]
        start = view.pos(tgt)[:2]
        d = unit(goal - start)
        n = _perp(d)
        cam_xy = np.asarray(view.raw["camera"]["T_world_cam"], float)[:2, 3]
        if n @ (cam_xy - start) > 0:
            n = -n  # the U opens away from the camera, where the workspace has room
        n = n * _sign(p["side"])
        half = _half_extent_along(view.size(obs), view.yaw(obs), n)
        off = half + self.PALM_HALF_M + p["clear"]
        r = 0.5 * float(max(view.size(tgt)[:2]))
        end = goal + d * p["over"] * r
        return tgt, obs, [start, start + n * off, end + n * off, end], r

    def build(self, view, instruction, p):
        tgt, obs, pts, r = self._route(view, instruction, p)
        lead = 0.01 + math.sqrt(max(r * r - (self.CRADLE_W_M / 2) ** 2, 0.0))  # TCP behind the bottle's centre
        hi = view.safe_z()
        plan = view.plan(f"push {tgt} round {obs} in a U to the image's bottom-right")
        plan.to([*plan.p[:2], hi])
        for a, b in zip(pts[:-1], pts[1:]):
            e = unit(b - a)
            plan.rotate(opening_yaw(_perp(e)), "jaws side by side behind the bottle").grip(self.CRADLE_W_M, "cradle")
            plan.to(a - e * (lead + 0.05), "behind the bottle").z(self.PUSH_Z_M, "push low")
            plan.push(b - e * lead, "push").push(b - e * (lead + 0.05), "back off").z(hi, "lift over everything")
        return plan

    def judge(self, view, instruction, entry):
        tgt, obs = self._objects(view, instruction)
        objs = final_objects(entry)
        if tgt not in objs:
            return Judgement(False, f"{tgt} is missing from the final state", 0.0)
        o = objs[tgt]
        h = view.size(tgt)[2]
        base = np.asarray(o["position"], float) - geo.quat_to_matrix(np.asarray(o["orientation"], float))[:, 2] * h / 2
        u, v = image_pixel(view, base)
        (u0, u1), (v0, v1) = self._region(view)
        m_ = gates.AVOID_MARGIN_PX
        out_px = max(u0 + m_ - u, u - (u1 - m_), v0 + m_ - v, v - (v1 - m_), 0.0)
        contacts = (entry.get("context") or {}).get("contacts") or {}
        hit = any(val for k, val in contacts.items() if set(k.split("|")) == {tgt, obs})
        po0, po = view.pos(obs)[:2], np.asarray(objs[obs]["position"] if obs in objs else view.pos(obs))[:2]
        moved = float(np.linalg.norm(po - po0))
        tilt = tilt_deg(o["orientation"])
        ok = out_px <= 0 and not hit and tilt < gates.AVOID_TILT_DEG and moved < gates.AVOID_OBSTACLE_MOVE_M
        why = (f"base at pixel ({u:.0f}, {v:.0f}), {out_px:.0f} px outside the bottom-right target (with a "
               f"{m_:.0f} px margin), {'touched' if hit else 'no contact with'} {obs}, tilt {tilt:.0f} deg")
        score = 1.0 if ok else 0.9 * _closeness(out_px, 60.0) * (0.5 if hit else 1.0) * \
            (0.5 if tilt >= gates.AVOID_TILT_DEG else 1.0)
        return Judgement(ok, ("reached: " if ok else "failed: ") + why, score,
                         {"outside_px": out_px, "contact": float(hit), "tilt_deg": tilt, "u_px": u, "v_px": v})

    def correct(self, view, instruction, params, j):
        p = dict(params)
        if j.metrics.get("contact"):
            p["clear"] += 0.015
        if j.metrics.get("outside_px", 0.0) > 0:
            p["over"] = 0.0  # aim at the quadrant's centre
        return self.clip(p)


TASKS: list[OfflineTask] = [PushTask(), BowlTask(), PivotTask(), RopeTask(), DoughTask(), AvoidTask(), SweepTask()]


def match_task(instruction: str) -> OfflineTask:
    """The task whose instruction pattern matches; anything else needs a real VLM."""
    for t in TASKS:
        if t.pattern.search(instruction or ""):
            return t
    raise SimpactError(
        f"the offline backend (a deterministic stand-in, not a VLM) only knows the instruction patterns of the "
        f"lab tasks ({', '.join(t.name for t in TASKS)}); it cannot plan {instruction!r}. Use a VLM backend, "
        f"e.g. --vlm gemini:MODEL or --vlm openai:MODEL --base-url URL"
    )
