"""The generic offline strategies that carry an object in the hand (a stand-in, not a VLM): "pick up X [and hold it
...]" (``pick``), "put X in|on Y" (``place``), "stack X on Y" (``stack``)."""

from __future__ import annotations

import math

import numpy as np

from simpact.core import geometry as geo
from simpact.offline import gates
from simpact.offline.plan import Plan, SceneView
from simpact.offline.strategies.base import Judgement, clear_of, closeness, final_gripper, final_objects
from simpact.offline.strategies.generic import (
    GenericTask,
    TopGrasp,
    bottom_z,
    goal_gate,
    grasp_z,
    in_hand,
    resolve,
    seen_lifted,
    seen_under,
    top_grasp,
)
from simpact.offline.strategies.move import tolerance

RIM_PINCH_DEPTH_M = 0.015  # the fingers close this far below the rim of a container too wide for the jaws
RIM_OPEN_M = 0.05  # the opening that straddles its wall


def pick_up(view: SceneView, plan: Plan, target: str, p, hi: float) -> tuple[TopGrasp, float, np.ndarray]:
    """Append a top grasp of ``target`` to ``plan`` (above it at ``hi``, turn, open, down, close); return the
    grasp, its TCP height and the TCP's table-frame xy offset from the object's centre.

    A bowl or an open box wider than the jaws open is pinched by its wall instead, on the side nearer the hand
    along the jaw axis, ``RIM_PINCH_DEPTH_M`` below the rim: the offset then says where the hand holds it."""
    grasp = top_grasp(view, target, p["open_extra"])
    c = view.pos(target)
    plan.to([*plan.p[:2], max(hi, plan.p[2])], "clear the objects")
    o = view.objects[target]
    if grasp.extent_m + p["open_extra"] > gates.GRIPPER_MAX_OPEN_M and (
        o.get("shape") in ("bowl", "open_box") or o.get("container")
    ):
        wall = float((o.get("container") or {}).get("wall_thickness") or gates.ASSUMED_WALL_M)
        jaw = math.radians(float(view.raw["gripper"].get("jaw_axis_yaw_deg", math.degrees(view.gripper_yaw) + 90)))
        j = np.array([math.cos(jaw), math.sin(jaw)])
        R = geo.quat_to_matrix(np.asarray(o.get("orientation", (1, 0, 0, 0)), float))[:2, :2]
        half = float(np.abs(R.T @ j) @ (view.size(target)[:2] / 2))  # the object's half extent along the jaws
        walls = [c[:2] + side * (half - wall / 2) * j for side in (1.0, -1.0)]
        at = min(walls, key=lambda w: float(np.linalg.norm(w - plan.p[:2])))
        z = max(view.top_z(target) - RIM_PINCH_DEPTH_M, gates.FINGERTIP_REACH_M + gates.TABLE_CLEARANCE_M)
        plan.to(at, "above its wall, jaws across it").grip(RIM_OPEN_M, "open to straddle the wall")
        plan.z(z, "fingers round the wall").grip(0.0, "pinch the wall")
        return TopGrasp(view.gripper_yaw, 0.0, wall, RIM_OPEN_M), z, at - c[:2]
    z = grasp_z(view, target, p["depth"])
    plan.to(c[:2], "above it")
    if abs(grasp.turn_deg) > 0.5:
        plan.rotate(grasp.yaw, f"jaws across it (turn {grasp.turn_deg:+.0f} deg)")
    plan.grip(grasp.open_m, "open wider than it").z(z, "jaws round it").grip(0.0, "close on it")
    return grasp, z, np.zeros(2)


def _tilt(o) -> float:
    return float(np.degrees(geo.tilt_angle(np.asarray(o["orientation"], float)))) if "orientation" in o else 0.0


class PickTask(GenericTask):
    """Grasp the object from above (jaws across its narrower side, or keeping the yaw for a round one), lift it
    and hold it where the instruction says: at a goal given from where it is now and a height above the table,
    or lifted by N cm (10 cm when no height is given).

    Parameters: ``depth`` how far below its top the jaws close (fraction of its height), ``open_extra`` the
    opening beyond its width, ``dx``/``dy``/``dz`` a correction of the hold point (the optimizer's).
    """

    name = "pick"
    forms = ("pick",)
    defaults = {"depth": 0.5, "open_extra": 0.025, "dx": 0.0, "dy": 0.0, "dz": 0.0}
    ranges = {"depth": (0.35, 0.65), "open_extra": (0.015, 0.035)}

    def _setup(self, view, instruction):
        g = self.goal(instruction)
        target = resolve(view, g.object, role="target")
        c = view.pos(target)
        xy = c[:2] + np.asarray(g.offset_m or (0.0, 0.0), float)
        z = g.height_m if g.height_m is not None else c[2] + (g.lift_m or 0.0)
        return g, target, c, np.array([xy[0], xy[1], z])

    def build(self, view, instruction, p):
        g, target, c, goal = self._setup(view, instruction)
        hi = view.safe_z()
        plan = view.plan(
            f"grasp {target} {p['depth']:.2f} of its height below the top and hold its centre at "
            f"({goal[0]:.3f}, {goal[1]:.3f}, {goal[2]:.3f})"
        )
        _, z, held_at = pick_up(view, plan, target, p, hi)
        tcp = goal + np.array([held_at[0], held_at[1], z - c[2]]) + np.array([p["dx"], p["dy"], p["dz"]])
        plan.z(max(tcp[2], z + 0.05), "lift it off the table").to(tcp[:2], "carry it over the goal")
        plan.z(tcp[2], "its centre at the goal height").to(tcp, "hold it still")
        return plan

    def judge(self, view, instruction, entry):
        g, target, c, goal = self._setup(view, instruction)
        objs = final_objects(entry)
        size = view.size(target)
        if target in objs:
            o = objs[target]
            pos, size = seen_lifted(view, o, target)
            held = in_hand(entry, pos, size)
            lifted = bottom_z(size, o.get("orientation", (1, 0, 0, 0)), pos) >= gates.LIFTED_M
            seen = "its centre"
        else:  # a real outcome can lose a held object behind the hand: then only the closed hand tells
            grip = final_gripper(entry)
            w = float(grip.get("width", 0.1))
            if not (0.3 * float(np.min(size[:2])) <= w <= float(np.max(size[:2])) + 0.01):
                return Judgement(False, f"{target} is missing from the final state and the hand holds nothing", 0.0)
            pos = np.asarray(grip["position"], float)
            held = lifted = pos[2] >= float(size[2]) / 2 + gates.LIFTED_M
            seen = f"not seen (the hand, {w * 100:.1f} cm open, holds something there): the hand"
        tol = tolerance(g, 0.0)
        gate = goal_gate(entry, tol)
        err = pos - goal
        e = float(np.linalg.norm(err))
        m = {"error_m": e, "error_x_m": float(err[0]), "error_y_m": float(err[1]), "error_z_m": float(err[2])}
        m.update(held=float(held), lifted=float(lifted))
        ok = held and lifted and e <= gate
        why = (
            f"{target}: {seen} is {e * 100:.1f} cm from the goal ({err[0] * 100:+.1f}, {err[1] * 100:+.1f}, "
            f"{err[2] * 100:+.1f} cm; needs <= {gate * 100:.1f} cm; asked: within {tol * 100:.1f} cm), "
            f"{'held' if held else 'not held'}, {'lifted' if lifted else 'on the table'}"
        )
        score = 1.0 if ok else 0.9 * closeness(e, tol) * (1.0 if held else 0.4) * (1.0 if lifted else 0.5)
        return Judgement(ok, ("done: " if ok else "not done: ") + why, score, m)

    def correct(self, view, instruction, params, j):
        p = dict(params)
        if j.metrics.get("held", 1.0) < 0.5:  # dropped or never caught: a deeper grasp
            p["depth"] = min(p["depth"] + 0.1, 0.75)
        for k in ("x", "y", "z"):
            p[f"d{k}"] -= j.metrics.get(f"error_{k}_m", 0.0)
        return self.clip(p)

    def verify(self, view, instruction, params):
        ok = 0.3 <= params.get("depth", 0.0) <= 0.7
        return Judgement(ok, f"grasp {params.get('depth', 0):.2f} of the height below the top", 0.7 if ok else 0.3)


class PlaceTask(GenericTask):
    """Pick the object up, carry it above the support (or container) and set it down there: its bottom ``drop``
    above the support's top (released above a container's rim), let go, and lift the hand straight up.

    Parameters: as :class:`PickTask` for the grasp; ``drop`` the release height; ``dx``/``dy`` a correction of
    the placement (the optimizer's: minus the measured offset).
    """

    name = "place"
    forms = ("place",)
    defaults = {"depth": 0.5, "open_extra": 0.025, "drop": 0.01, "dx": 0.0, "dy": 0.0}
    ranges = {"depth": (0.35, 0.65), "open_extra": (0.015, 0.035), "drop": (0.003, 0.02)}

    def _setup(self, view, instruction):
        g = self.goal(instruction)
        target = resolve(view, g.object, role="target")
        assert g.support is not None  # place and stack always name one
        support = resolve(view, g.support, role="support", exclude=[target])
        return g, target, support

    def build(self, view, instruction, p):
        g, target, support = self._setup(view, instruction)
        c, s = view.pos(target), view.pos(support)
        hi = max(view.safe_z(), view.top_z(support) + view.size(target)[2] + 0.05)
        plan = view.plan(f"pick {target} up and set it {g.relation} {support}, released {p['drop'] * 100:.1f} cm up")
        _, z, held_at = pick_up(view, plan, target, p, hi)
        below = z - (c[2] - view.size(target)[2] / 2)  # the TCP above the object's bottom
        over = np.array([s[0] + p["dx"], s[1] + p["dy"]]) + held_at
        z_put = view.top_z(support) + p["drop"] + below
        plan.z(max(hi, z_put + 0.03), "lift it clear").to(over, f"carry it over {support}")
        plan.z(z_put, f"lower it onto {support}" if g.relation == "on" else f"lower it to {support}'s rim")
        plan.release("let go").z(max(hi, z_put + 0.08), "lift the hand straight up")
        return plan

    def judge(self, view, instruction, entry):
        g, target, support = self._setup(view, instruction)
        objs = final_objects(entry)
        if target not in objs or support not in objs:
            return Judgement(False, f"{target} or {support} is missing from the final state", 0.0)
        o, so = objs[target], objs[support]
        pos, size = seen_lifted(view, o, target)
        spos, ssize, sq = seen_under(view, so, support)
        yaw = math.atan2(*_heading(sq))
        local = np.array([[math.cos(yaw), math.sin(yaw)], [-math.sin(yaw), math.cos(yaw)]]) @ (pos[:2] - spos[:2])
        half = ssize[:2] / 2
        bottom = bottom_z(size, o.get("orientation", (1, 0, 0, 0)), pos)
        s_top = 2 * spos[2] - bottom_z(ssize, sq, spos)
        tilt = _tilt(o)
        rel = float(final_gripper(entry).get("width", 0.0)) >= min(float(np.min(size[:2])) + 0.005, 0.09) and clear_of(
            entry, pos, size
        )
        if g.relation == "in":
            wall = float(((view.objects[support].get("container") or {}).get("wall_thickness")) or 0.0)
            inside = bool(np.all(np.abs(local) <= half - wall))
            placed = inside and bottom < s_top and bottom > s_top - ssize[2] - 0.01
            where = (
                f"centre {'inside' if inside else 'outside'} its walls, bottom "
                f"{(bottom - s_top) * 100:+.1f} cm from the rim"
            )
        else:
            frac = 1.0 if entry.get("source") == "real" else gates.ON_CENTRE_FRAC
            inside = bool(np.all(np.abs(local) <= frac * half))
            placed = inside and abs(bottom - s_top) <= gates.ON_GAP_M
            where = (
                f"centre {np.linalg.norm(local) * 100:.1f} cm off its centre (needs within "
                f"{frac:.0%} of its half size), bottom {(bottom - s_top) * 100:+.1f} cm from its top"
            )
        ok = placed and tilt < gates.RESTING_TILT_DEG and rel
        off = pos[:2] - spos[:2]
        m = {"offset_x_m": float(off[0]), "offset_y_m": float(off[1]), "gap_m": float(bottom - s_top)}
        m.update(tilt_deg=tilt, released=float(rel), placed=float(placed))
        why = (
            f"{target} {g.relation} {support}: {where}, tilt {tilt:.0f} deg, "
            f"{'released and clear' if rel else 'still held'}"
        )
        score = (
            1.0
            if ok
            else 0.9
            * closeness(float(np.linalg.norm(off)), float(np.max(half)))
            * (1.0 if placed else 0.6)
            * (1.0 if rel else 0.7)
            * (1.0 if tilt < gates.RESTING_TILT_DEG else 0.5)
        )
        return Judgement(ok, ("done: " if ok else "not done: ") + why, score, m)

    def correct(self, view, instruction, params, j):
        p = dict(params)
        p["dx"] -= j.metrics.get("offset_x_m", 0.0)
        p["dy"] -= j.metrics.get("offset_y_m", 0.0)
        if j.metrics.get("tilt_deg", 0.0) >= gates.RESTING_TILT_DEG:
            p["drop"] *= 0.5
            p["depth"] = min(p["depth"] + 0.1, 0.7)
        return self.clip(p)

    def verify(self, view, instruction, params):
        ok = params.get("drop", 1.0) <= 0.03
        return Judgement(ok, f"released {params.get('drop', 0) * 100:.1f} cm above the support", 0.7 if ok else 0.3)


class StackTask(PlaceTask):
    """ "Stack X on Y": :class:`PlaceTask` with the relation "on"."""

    name = "stack"
    forms = ("stack",)


def _heading(q_wxyz) -> tuple[float, float]:
    R = geo.quat_to_matrix(np.asarray(q_wxyz, float))
    return float(R[1, 0]), float(R[0, 0])
