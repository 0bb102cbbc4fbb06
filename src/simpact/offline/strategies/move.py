"""The generic offline strategy for "push X ..." and "pull X ..." to a goal the instruction states (a stand-in, not
a VLM): "Push the red puck 25 cm forward and 6 cm to the left of where it is now, to within 5 cm."."""

from __future__ import annotations

import numpy as np

from simpact.offline import gates
from simpact.offline.plan import SceneView, unit
from simpact.offline.strategies.base import Judgement, closeness, final_objects, half_extent_along, tilt_deg
from simpact.offline.strategies.generic import (
    ROUND_SHAPES,
    GenericTask,
    goal_gate,
    grasp_z,
    pusher_half_depth,
    resolve,
    route,
    snapshots,
    top_grasp,
)


def tolerance(goal, distance_m: float) -> float:
    """The goal's tolerance: as stated, else a share of an approximate distance, else the default."""
    if goal.tolerance_m is not None:
        return float(goal.tolerance_m)
    if goal.approximate:
        return max(gates.DEFAULT_TOLERANCE_M, gates.APPROX_TOLERANCE_FRAC * distance_m)
    return gates.DEFAULT_TOLERANCE_M


class MoveTask(GenericTask):
    """Move an object over the table by the offset the instruction states, in one of two ways the samples mix:

    - *push* (``pinch`` < 0.5): the closed jaws come down behind the object (beyond it for a pull: the side
      away from the goal) at ``z_frac`` of its height and slide it along the offset, ``reach`` of the way;
    - *pinch and slide* (``pinch`` >= 0.5, and always when another object is in the way: a push cannot turn a
      corner): the jaws close round its lower part (``depth`` below its top) and drag it on the table along a
      route that keeps clear of the other objects, then let go.

    ``dx``/``dy`` correct the end point (the optimizer moves them by minus the measured error).
    """

    name = "push"
    forms: tuple[str, ...] = ("push",)
    defaults = {"pinch": 0.25, "z_frac": 0.3, "reach": 1.0, "depth": 0.6, "dx": 0.0, "dy": 0.0}
    ranges = {"pinch": (0.0, 1.0), "z_frac": (0.15, 0.5), "reach": (0.95, 1.05), "depth": (0.45, 0.75)}
    STANDOFF_M = 0.02  # the pusher starts this far behind the object's face: room to come down clear of it

    def _setup(self, view: SceneView, instruction: str):
        g = self.goal(instruction)
        target = resolve(view, g.object, role="target")
        offset = np.asarray(g.offset_m or (0.0, 0.0), float)
        c = view.pos(target)
        return g, target, c, c[:2] + offset, offset

    def build(self, view, instruction, p):
        g, target, c, goal_xy, offset = self._setup(view, instruction)
        dist = float(np.linalg.norm(offset))
        d = unit(offset) if dist > 1e-6 else np.array([1.0, 0.0])
        hi = view.safe_z()
        end_goal = c[:2] + p["reach"] * offset + np.array([p["dx"], p["dy"]])
        verb = "pull" if g.form == "pull" else "push"
        clear = half_extent_along(view.size(target), view.yaw(target), [0.0, 1.0]) + gates.ROUTE_CLEARANCE_M
        if view.objects[target].get("shape") in ROUND_SHAPES:
            clear = view.size(target)[0] / 2 + gates.ROUTE_CLEARANCE_M
        path = route(view, c[:2], end_goal, max(clear, gates.PALM_HALF_WIDTH_M + 0.005), exclude=[target])
        if p["pinch"] >= 0.5 or len(path) > 1:  # a push cannot turn a corner: a route round an obstacle is pinched
            grasp = top_grasp(view, target, 0.02)
            z = grasp_z(view, target, p["depth"])
            plan = view.plan(
                f"pinch {target} low ({p['depth']:.2f} of its height below the top) and drag it "
                f"{dist * 100:.0f} cm on the table to the goal"
                + (f" via {len(path) - 1} corner(s) round the obstacles" if len(path) > 1 else "")
            )
            plan.to([*plan.p[:2], max(hi, plan.p[2])], "clear the objects").to(c[:2], "above it")
            if abs(grasp.turn_deg) > 0.5:
                plan.rotate(grasp.yaw, "jaws across it")
            plan.grip(grasp.open_m, "open round it").z(z, "jaws round its lower part").grip(0.0, "pinch it")
            for i, q in enumerate(path):
                plan.push(q, "slide it on the table to the goal" if i == len(path) - 1 else "round an obstacle")
            plan.release("let go").z(hi, "retract")
            return plan
        size, yaw = view.size(target), view.yaw(target)
        h = size[0] / 2 if view.objects[target].get("shape") in ROUND_SHAPES else half_extent_along(size, yaw, d)
        ph = pusher_half_depth(d, view.gripper_yaw)
        height = view.top_z(target)
        z_low = gates.FINGERTIP_REACH_M + gates.TABLE_CLEARANCE_M
        z_push = float(np.clip(p["z_frac"] * height, z_low, max(height - gates.FINGER_HALF_DEPTH_M, z_low)))
        start = c[:2] - d * (h + ph + self.STANDOFF_M)
        end = end_goal - d * (h + ph)
        plan = view.plan(
            f"close the fingers and {verb} {target} {dist * 100:.0f} cm along ({d[0]:+.2f}, {d[1]:+.2f}) at "
            f"{z_push * 100:.1f} cm height"
        )
        plan.grip(0.0, "closed fingers make a pusher")
        plan.to([*plan.p[:2], max(hi, plan.p[2])], "clear the objects").to(start, "on the far side from the goal")
        plan.z(z_push, "down beside it").push(end, f"{verb} it to the goal")
        plan.push(end - d * self.STANDOFF_M, "back off").z(hi, "retract")
        return plan

    def judge(self, view, instruction, entry):
        g, target, c, goal_xy, offset = self._setup(view, instruction)
        objs = final_objects(entry)
        if target not in objs:
            return Judgement(False, f"{target} is missing from the final state", 0.0)
        tol = tolerance(g, float(np.linalg.norm(offset)))
        gate = goal_gate(entry, tol)
        pos = np.asarray(objs[target]["position"], float)
        err = pos[:2] - goal_xy
        e = float(np.linalg.norm(err))
        tilt = tilt_deg(objs[target]["orientation"]) if "orientation" in objs[target] else 0.0
        z0 = float(((entry.get("initial") or {}).get("objects", {}).get(target) or {}).get("position", c)[2])
        zs = [float(s["objects"][target]["position"][2]) for s in snapshots(entry) if target in s.get("objects", {})]
        rise = max([float(pos[2]), *zs]) - z0
        m = {"error_m": e, "error_x_m": float(err[0]), "error_y_m": float(err[1]), "tilt_deg": tilt, "rise_m": rise}
        toppled = g.keep_upright and tilt >= gates.PUSH_TOPPLE_DEG
        lifted = g.keep_on_table and rise > gates.LIFTED_M
        ok = e <= gate and not toppled and not lifted
        why = (
            f"{target} ends {e * 100:.1f} cm from the goal ({err[0] * 100:+.1f} cm forward, {err[1] * 100:+.1f} cm "
            f"left of it; needs <= {gate * 100:.1f} cm; asked: within {tol * 100:.0f} cm), tilt {tilt:.0f} deg"
            + (f", lifted {rise * 100:.1f} cm" if g.keep_on_table else "")
        )
        score = 1.0 if ok else 0.9 * closeness(e, tol) * (0.5 if toppled else 1.0) * (0.5 if lifted else 1.0)
        return Judgement(ok, ("done: " if ok else "not done: ") + why, score, m)

    def correct(self, view, instruction, params, j):
        p = dict(params)
        p["dx"] -= j.metrics.get("error_x_m", 0.0)
        p["dy"] -= j.metrics.get("error_y_m", 0.0)
        if j.metrics.get("tilt_deg", 0.0) >= gates.PUSH_TOPPLE_DEG:
            p["z_frac"] = min(p["z_frac"] * 0.5, 0.15)
        return self.clip(p)

    def verify(self, view, instruction, params):
        ok = params.get("z_frac", 1.0) < 0.6 and abs(params.get("reach", 0.0) - 1.0) < 0.1
        return Judgement(
            ok,
            f"{'pinch and slide' if params.get('pinch', 0) >= 0.5 else 'push'}, height "
            f"{params.get('z_frac', 0):.2f} of the object's, reach {params.get('reach', 0):.2f} of the distance",
            0.8 if ok else 0.2,
        )


class PullTask(MoveTask):
    """ "Pull X ...": :class:`MoveTask` with the pusher coming down beyond the object, drawing it back."""

    name = "pull"
    forms = ("pull",)
