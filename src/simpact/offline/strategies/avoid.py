"""The offline strategy for instructions like the avoid_obstacle task's (a stand-in, not a VLM)."""

from __future__ import annotations

import math
import re

import numpy as np

from simpact.core import geometry as geo
from simpact.errors import SimpactError
from simpact.offline import gates
from simpact.offline.plan import SceneView, opening_yaw, unit
from simpact.offline.strategies.base import (
    Judgement,
    OfflineTask,
    closeness,
    final_objects,
    half_extent_along,
    perp,
    sign,
    size_in,
    tilt_deg,
)
from simpact.sim.gripper_geometry import PALM_HALF_EXTENTS_M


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
    CRADLE_FRAC = 0.6  # jaw opening while pushing, as a fraction of the bottle's diameter: it sits between them
    PUSH_HEIGHT_FRAC = 0.1  # TCP height while pushing, as a fraction of the bottle's height (a low, stable push)
    PALM_HALF_M = float(PALM_HALF_EXTENTS_M[1])  # the palm spans the push line (the tool's geometry)
    PALM_AHEAD_M = float(PALM_HALF_EXTENTS_M[0])  # the palm reaches this far ahead of the TCP along the push
    PALM_CLEARANCE_M = 0.02  # the palm's front this far from the bottle where a push starts (a tracking arm overshoots)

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
        n = perp(d)
        cam_xy = np.asarray(view.raw["camera"]["T_world_cam"], float)[:2, 3]
        if n @ (cam_xy - start) > 0:
            n = -n  # the U opens away from the camera, where the workspace has room
        n = n * sign(p["side"])
        half = half_extent_along(view.size(obs), view.yaw(obs), n)
        off = half + self.PALM_HALF_M + p["clear"]
        r = 0.5 * float(max(view.size(tgt)[:2]))
        end = goal + d * p["over"] * r
        return tgt, obs, [start, start + n * off, end + n * off, end], r

    def build(self, view, instruction, p):
        tgt, obs, pts, r = self._route(view, instruction, p)
        cradle = float(np.clip(self.CRADLE_FRAC * 2 * r, 0.02, 0.08))
        # The fingertips touch the bottle's circle where the jaws' gap meets it; the TCP sits their depth behind.
        lead = gates.FINGER_HALF_DEPTH_M + math.sqrt(max(r * r - (cradle / 2) ** 2, 0.0))
        # Each push starts and ends where the palm's front face is a clearance away from the bottle's side.
        standoff = r + self.PALM_AHEAD_M + self.PALM_CLEARANCE_M - lead
        z_push = max(self.PUSH_HEIGHT_FRAC * view.size(tgt)[2], gates.FINGERTIP_REACH_M + gates.TABLE_CLEARANCE_M)
        hi = view.safe_z()
        plan = view.plan(f"push {tgt} round {obs} in a U to the image's bottom-right")
        plan.to([*plan.p[:2], hi])
        for a, b in zip(pts[:-1], pts[1:], strict=False):
            e = unit(b - a)
            plan.rotate(opening_yaw(perp(e)), "jaws side by side behind the bottle").grip(cradle, "cradle")
            plan.to(a - e * (lead + standoff), "behind the bottle").z(z_push, "push low")
            plan.push(b - e * lead, "push").push(b - e * (lead + standoff), "back off").z(hi, "lift over everything")
        return plan

    def judge(self, view, instruction, entry):
        tgt, obs = self._objects(view, instruction)
        objs = final_objects(entry)
        if tgt not in objs:
            return Judgement(False, f"{tgt} is missing from the final state", 0.0)
        o = objs[tgt]
        h = size_in(view, objs, tgt)[2]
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
        why = (
            f"base at pixel ({u:.0f}, {v:.0f}), {out_px:.0f} px outside the bottom-right target (with a "
            f"{m_:.0f} px margin), {'touched' if hit else 'no contact with'} {obs}, tilt {tilt:.0f} deg"
        )
        score = (
            1.0
            if ok
            else 0.9 * closeness(out_px, 60.0) * (0.5 if hit else 1.0) * (0.5 if tilt >= gates.AVOID_TILT_DEG else 1.0)
        )
        return Judgement(
            ok,
            ("reached: " if ok else "failed: ") + why,
            score,
            {"outside_px": out_px, "contact": float(hit), "tilt_deg": tilt, "u_px": u, "v_px": v},
        )

    def correct(self, view, instruction, params, j):
        p = dict(params)
        if j.metrics.get("contact"):
            p["clear"] += 0.015
        if j.metrics.get("outside_px", 0.0) > 0:
            p["over"] = 0.0  # aim at the quadrant's centre
        return self.clip(p)
