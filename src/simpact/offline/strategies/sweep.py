"""The offline strategy for instructions like the sweeping task's (a stand-in, not a VLM)."""

from __future__ import annotations

import math
import re

import numpy as np

from simpact.errors import SimpactError
from simpact.offline import gates
from simpact.offline.plan import opening_yaw, unit, yaw_of
from simpact.offline.strategies.base import (
    Judgement,
    OfflineTask,
    final_objects,
    perp,
    size_in,
)


# ---- sweeping ---------------------------------------------------------------------------------------------------
def container(view, name: str) -> dict:
    """The perceived container geometry of object ``name`` from the scene context (empty for a plain box), with
    lengths keyed ``*_m`` (the context states metres once, for the whole scene)."""
    c = dict(view.objects[name].get("container") or {})
    for k in ("wall_thickness", "floor_height", "ramp_length", "wing_length"):
        if k in c and f"{k}_m" not in c:
            c[f"{k}_m"] = c.pop(k)
    return c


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
        """(centre xy, u, q, half length along u, half width along q): u points into the box through its mouth
        (the perceived container's open side; for a box without one, the box axis most nearly along
        ``toward_xy``, from the beans to the box), q across it."""
        cb = view.pos(box)[:2]
        sx, sy = view.size(box)[:2]
        a = view.yaw(box)
        axes = [
            (np.array([math.cos(a), math.sin(a)]), 0.5 * sx, 0.5 * sy),
            (np.array([-math.sin(a), math.cos(a)]), 0.5 * sy, 0.5 * sx),
        ]
        mouth = container(view, box).get("mouth_direction")
        d = -unit(np.asarray(mouth, float)[:2]) if mouth is not None else unit(toward_xy)
        u, half_len, half_w = max(axes, key=lambda ax: abs(float(ax[0] @ d)))
        u = u if u @ d >= 0 else -u
        return cb, u, perp(u), half_len, half_w

    def build(self, view, instruction, p):
        beans, box = self._objects(view, instruction)
        K = np.asarray(view.objects[beans]["keypoints"], float)
        out = ~_inside_footprint(K, view.pos(box), view.size(box), view.yaw(box))
        K = K[out] if out.any() else K  # after a partial sweep: only what is still outside
        cb0 = view.pos(box)[:2]
        cb, u, q, half_len, half_w = self._box_frame(view, box, cb0 - K[:, :2].mean(0))
        along = (K[:, :2] - cb) @ u  # < 0: in front of the box
        lat = (K[:, :2] - cb) @ q
        # The container as perception measured it: walls, the floor's step at the mouth, the ramp, the wings.
        c = container(view, box)
        W = float(c.get("wall_thickness_m", 0.0))
        ramp = float(c.get("ramp_length_m", 0.0))
        wing_deg = float(c.get("wing_angle_deg") or 0.0)
        funnel = float(c.get("wing_length_m", 0.0)) * math.cos(math.radians(wing_deg)) + gates.SWEEP_FUNNEL_LEAD_M
        half = gates.SWEEP_PADDLE_HALF_M + gates.SWEEP_WALL_CLEAR_M  # paddle half width plus clearance
        lat_max = max(half_w - W - half, 0.0)
        spread = min(p["spread"], 1.0)  # wider runs the paddle into the funnel's wings
        hi, z, up = view.safe_z(), p["z"], float(c.get("floor_height_m", 0.0))
        foot_a = -half_len - ramp - gates.FINGER_HALF_DEPTH_M  # the paddle's face at the ramp's foot
        lip_a = -half_len - 0.004  # on the floor just inside the mouth
        deep_a = p["reach"] * (half_len - W - 0.025)
        tip_a = -half_len - funnel
        tan_f = math.tan(math.radians(wing_deg))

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
        frac = float(np.mean(_inside_footprint(K, pos, size_in(view, objs, box), yaw))) if len(K) else 0.0
        ok = frac >= gates.SWEEP_MIN_FRACTION
        return Judgement(
            ok,
            f"{frac * 100:.0f} % of the bean keypoints inside the box footprint "
            f"(needs {gates.SWEEP_MIN_FRACTION * 100:.0f} %)",
            1.0 if ok else 0.95 * frac,
            {"fraction": frac},
        )

    def correct(self, view, instruction, params, j):
        p = dict(params)
        if not j.success:  # beans left outside: strokes that end deeper in the box keep more of them in
            p["reach"] = min(p["reach"] + 0.1, self.ranges["reach"][1])
        return self.clip(p)
