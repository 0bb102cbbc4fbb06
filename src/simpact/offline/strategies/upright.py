"""The generic offline strategy for "lift X upright" / "stand X upright on one end" (a stand-in, not a VLM):
ManiSkill's "Lift the red and blue peg (24 cm long, lying on the table) and stand it upright on one end on the
table."."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from simpact.core import geometry as geo
from simpact.offline import gates
from simpact.offline.plan import SceneView, opening_yaw, wrap
from simpact.offline.strategies.base import Judgement, closeness, final_objects, perp, released, size_in
from simpact.offline.strategies.generic import GenericTask, bottom_z, grasp_z, resolve
from simpact.offline.strategies.pivot import PitchPlan


@dataclass(frozen=True)
class _Frame:
    """The turns of an upright plan: the TCP yaw that grasps across the long axis, the yaw that then turns the long
    axis to ``UPRIGHT_TURN_DEG`` off forward, the pitch's heading and sense, the direction the hand points when done
    (xy) and the direction, in the object as it lies, of the end that goes up (xy)."""

    grasp_yaw: float
    tcp_yaw: float
    heading: float
    sign: float  # the pitch goes from pi to pi - sign * arc
    approach: np.ndarray
    up: np.ndarray


class UprightTask(GenericTask):
    """Grasp the lying object across its long axis towards the end that is to go up, lift it clear of the table,
    carry it to where the hand started (a pose the arm reaches), turn it so that its long axis lies 45 degrees off
    the forward axis (``UPRIGHT_TURN_DEG``), pitch the hand a quarter turn about the jaw axis so the long axis
    stands vertical, lower it until its lower end is ``drop`` above the table, let go and back the hand off along
    its approach, then lift.

    Grasping near the upper end makes both ways a hand can hold it end alike: a firm grasp turns it with the
    hand, and a grasp it can pivot in (the jaws' contacts are a hinge about the jaw axis) lets it hang plumb
    below the jaws, its long side down, as soon as it is lifted. The pitch needs the optimizer's ``move``
    (delta roll/pitch/yaw, :class:`PitchPlan`); the sampling primitives cannot pitch, so their rendering lifts
    and lowers the object lying, which simulation rejects.

    Parameters: ``shift`` where along the long axis the jaws close (fraction of the length from the centre,
    towards the end that goes up), ``depth`` how far below the top (fraction of the thickness), ``arc_deg`` the
    pitch (90: vertical), ``drop`` the release height of the lower end, ``lift`` the height of the turn above
    what the length needs.
    """

    name = "upright"
    forms = ("upright",)
    defaults = {"shift": 0.2, "depth": 0.5, "arc_deg": 90.0, "drop": 0.004, "lift": 0.04}
    ranges = {
        "shift": (0.12, 0.28),
        "depth": (0.4, 0.6),
        "arc_deg": (88.0, 92.0),
        "drop": (0.002, 0.008),
        "lift": (0.03, 0.06),
    }

    def _setup(self, view: SceneView, instruction: str):
        g = self.goal(instruction)
        target = resolve(view, g.object, role="target")
        size, yaw = view.size(target), view.yaw(target)
        long_ax = int(np.argmax(size[:2]))
        u = np.array([math.cos(yaw), math.sin(yaw)]) if long_ax == 0 else np.array([-math.sin(yaw), math.cos(yaw)])
        return g, target, u, float(size[long_ax])

    @staticmethod
    def _frame(u: np.ndarray) -> _Frame:
        """The turns of the plan for a long axis ``u`` (see :class:`_Frame`)."""
        grasp_yaw = opening_yaw(perp(u))
        # Turn the long axis to UPRIGHT_TURN_DEG either side of forward (the smaller turn): the pitch then points
        # the hand ahead and to that side.
        axis_deg = math.degrees(math.atan2(u[1], u[0]))
        turn = min(
            ((t - axis_deg + 90.0) % 180.0 - 90.0 for t in (gates.UPRIGHT_TURN_DEG, -gates.UPRIGHT_TURN_DEG)), key=abs
        )
        tcp_yaw = wrap(grasp_yaw + math.radians(turn))
        heading = wrap(tcp_yaw + math.pi)  # Rz(heading) Ry(pi) is that very TCP: no half turn at the first pitch
        h = np.array([math.cos(heading), math.sin(heading)])
        sign = 1.0 if h[0] >= 0 else -1.0  # pitch pi -> pi - sign * arc points the hand along sign * h: ahead
        approach = sign * h
        c, s_ = math.cos(math.radians(-turn)), math.sin(math.radians(-turn))
        up = np.array([c * approach[0] - s_ * approach[1], s_ * approach[0] + c * approach[1]])
        return _Frame(grasp_yaw, tcp_yaw, heading, sign, approach, up)

    def build(self, view, instruction, p):
        g, target, u, length = self._setup(view, instruction)
        c = view.pos(target)
        hi = view.safe_z()
        z = grasp_z(view, target, p["depth"])
        f = self._frame(u)
        grip_xy = c[:2] + f.up * p["shift"] * length  # towards the end that goes up
        half_low = length / 2 + p["shift"] * length  # the grasp point's distance from the end that goes down
        base = view.plan(
            f"grasp {target} {p['shift'] * length * 100:.0f} cm off its middle, turn it and pitch it upright, "
            "stand it on its end"
        )
        plan = PitchPlan(base.start_p, base.start_yaw, base.start_width, base.workspace, base.description)
        plan.heading, plan.pitches = f.heading, []
        plan.rotate(f.grasp_yaw, "jaws across the long axis")
        width = float(min(view.size(target)[:2]))
        plan.grip(min(width + 0.03, gates.GRIPPER_MAX_OPEN_M), "open")
        plan.to([*plan.p[:2], max(hi, plan.p[2])], "clear the objects").to(grip_xy, "above the grasp point")
        plan.z(z, "jaws round it").grip(0.0, "close on it")
        z_turn = max(hi, half_low + p["lift"] + width)
        plan.z(z_turn, "lift it clear of the table")
        # Turn it where the hand was when the scene was seen (a pose the arm reaches), to point the hand ahead and to
        # the side once pitched (see UPRIGHT_TURN_DEG).
        plan.to(view.gripper_p[:2], "carry it to where the hand started")
        plan.rotate(f.tcp_yaw, f"turn its long axis {gates.UPRIGHT_TURN_DEG:.0f} deg off the forward axis")
        n = max(2, math.ceil(p["arc_deg"] / 15.0))
        for a in np.linspace(0.0, math.radians(p["arc_deg"]), n + 1)[1:]:
            plan.pitch_to(plan.p.copy(), math.pi - f.sign * a, f"pitch it up ({math.degrees(a):.0f} deg)")
        # Once vertical its lower end is half_low below the TCP: set it down drop above the table.
        stand = np.array([plan.p[0], plan.p[1], half_low + p["drop"]])
        end = math.pi - f.sign * math.radians(p["arc_deg"])
        plan.pitch_to(stand, end, "lower it onto its end")
        plan.release("let go")
        back = stand - np.array([f.approach[0], f.approach[1], 0.0]) * (gates.FINGER_LENGTH_M + 0.03)
        plan.pitch_to(back, end, "back the hand off along its approach")
        plan.pitch_to([back[0], back[1], max(hi, stand[2] + 0.1)], end, "retract")
        return plan

    def judge(self, view, instruction, entry):
        g, target, u, length = self._setup(view, instruction)
        u = self._frame(u).approach
        objs = final_objects(entry)
        if target not in objs:
            return Judgement(False, f"{target} is missing from the final state", 0.0)
        o = objs[target]
        size = size_in(view, objs, target)
        R = geo.quat_to_matrix(np.asarray(o["orientation"], float))
        ax = R[:, int(np.argmax(size))]
        ax = ax if ax[2] >= 0 else -ax
        tilt = float(np.degrees(np.arccos(min(1.0, abs(ax[2])))))
        lean = float(np.degrees(math.atan2(float(ax[:2] @ u), ax[2])))  # signed, along u (the pitch plane)
        foot = bottom_z(size, o["orientation"], o["position"])
        rel = released(entry)
        m = {"tilt_deg": tilt, "lean_deg": lean, "foot_z_m": foot, "released": float(rel)}
        ok = tilt <= gates.UPRIGHT_TILT_DEG and foot <= gates.FOOT_Z_M and rel
        why = (
            f"{target}'s long axis {tilt:.1f} deg from vertical (needs <= {gates.UPRIGHT_TILT_DEG:.0f}), foot "
            f"{foot * 100:.1f} cm above the table, {'released' if rel else 'still held'}"
        )
        score = 1.0 if ok else 0.9 * closeness(max(tilt - gates.UPRIGHT_TILT_DEG, 0.0), 15.0) * (1.0 if rel else 0.7)
        return Judgement(ok, ("upright: " if ok else "not upright: ") + why, score, m)

    def correct(self, view, instruction, params, j):
        p = dict(params)
        tilt, lean = j.metrics.get("tilt_deg", 90.0), j.metrics.get("lean_deg", 0.0)
        if tilt > 45.0:  # never stood: lower it closer before letting go
            p["drop"] = max(p["drop"] * 0.5, 0.001)
        elif tilt > gates.UPRIGHT_TILT_DEG:
            # It leans along the pitch plane: pitch it by the lean further or back (a lean towards +u is too little).
            p["arc_deg"] += float(np.clip(lean, -6.0, 6.0))
        return self.clip(p)
