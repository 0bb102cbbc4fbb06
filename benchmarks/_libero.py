"""LIBERO scenes for ``benchmarks/worlds.py --worlds libero``: perception of the task objects against LIBERO's
ground truth, and fixed grasp-and-place plans rolled out in simpact's simulation and executed in LIBERO.

What perception is given, and why. The benchmark measures geometry: how well the scene simpact builds matches the
benchmark's, object by object. Two of perception's inputs come from a VLM in a real run, and here they are
stand-ins, said so in every report:

- Q1 (which objects): the task objects' names (LIBERO's BDDL names in words, "alphabet soup", "black bowl") with the
  shape class a VLM names for such a thing (``SHAPE_WORDS``), given as queries;
- the ``locate`` question (each object's box and a point on it): answered from the true object's visible pixels
  (``TruthLocator``), as a VLM that locates objects well would. How well the offline stand-in locates them is
  measured separately (``offline_grounding``): the fraction of task objects its answer puts within 3 cm.

Per task object: the centre error (the centres of the perceived and the true collision geometry's bounds), the
footprint (the sorted sides of each one's minimum-area rectangle) and height errors, and the symmetric Chamfer
distance between the perceived collision surface (the MuJoCo model simpact simulates, sampled) and LIBERO's
collision surface, all in the world frame. A task object is missed when nothing of its name is perceived within
5 cm of it; a perceived object (not a support perception added) that is within 3 cm of no LIBERO object is
spurious.

Fixed plans, from the perceived poses: the manipulated object grasped from above (across its narrow side; a bowl
too wide for the jaws by its rim) and lifted 10 cm, then carried over the goal object and released. The grasp
holds in simulation when the object rose 5 cm or more with the gripper; in LIBERO the same, from its ground truth;
the placement succeeds in simulation when the object's centre ends over the goal's footprint and above its base,
and in LIBERO when its own ``check_success()`` holds.
"""

from __future__ import annotations

import re
from typing import Any

import numpy as np

SUITES = ("libero_object", "libero_spatial")
MATCH_M = 0.05
SPURIOUS_M = 0.03
OPEN_M = 0.08  # the Panda hand's full opening
LIFT_M = 0.10
# The names and shape classes a VLM gives these objects (Q1's shape words).
RENAME = {
    "akita_black_bowl": "black bowl",
    "glazed_rim_porcelain_ramekin": "ramekin",
    "cookies": "cookie box",
    "flat_stove": "stove",
    "new_salad_dressing": "salad dressing",
}
SHAPE_WORDS = {
    "soup": "cylinder",
    "tomato sauce": "cylinder",
    "cream cheese": "box",
    "butter": "box",
    "pudding": "box",
    "milk": "box",
    "orange juice": "box",
    "cookie box": "box",
    "ketchup": "mesh",
    "bbq sauce": "mesh",
    "salad dressing": "mesh",
    "basket": "open_box",
    "bowl": "bowl",
    "ramekin": "bowl",
    "plate": "cylinder",
    "cabinet": "box",
    "stove": "box",
}


def query_name(bddl_name: str) -> str:
    base = re.sub(r"_\d+$", "", bddl_name)
    return RENAME.get(base, base.replace("_", " "))


def task_queries(gt: list[dict]) -> list:
    """The task objects as Q1 would name them: the manipulated one first, then the goal (BDDL order)."""
    from simpact.perception.objects import ObjectQuery

    out = []
    for k, g in enumerate(o for o in gt if o["task_object"]):
        name = query_name(g["name"])
        shape = next((s for w, s in SHAPE_WORDS.items() if w in name), None)
        out.append(ObjectQuery(name=name, kind="rigid", shape=shape, role="manipulated" if k == 0 else "support"))
    return out


def _points(rec: dict, key: str) -> np.ndarray:
    from simpact.worlds.bridge.wire import decode

    return np.asarray(decode(rec[key]), float).reshape(-1, 3)


class TruthLocator:
    """A VLM stand-in for the benchmark: ``locate`` requests are answered with each true object's visible pixels'
    box and their median pixel; everything else goes to the offline stand-in. Built from the observation in the
    world frame and the ground truth with surfaces."""

    name, model = "truth-locator", "libero-ground-truth"

    def __init__(self, observation, gt: list[dict]):
        from simpact.offline.backend import OfflineBackend

        self.offline = OfflineBackend()
        self.observation = observation
        self.by_name: dict[str, dict] = {}
        for g in sorted(gt, key=lambda g: not g["task_object"]):  # "black bowl" is the task's, not its twin
            self.by_name.setdefault(query_name(g["name"]), g)
        self.asked = 0

    def box(self, name: str) -> tuple[list[int], list[int]] | None:
        g = self.by_name.get(name)
        if g is None:
            return None
        cam = self.observation.camera
        K = cam.intrinsics
        P = _points(g, "surface_points_m")
        Pc = (P - cam.T[:3, 3]) @ cam.T[:3, :3]
        front = Pc[:, 2] > 0.05
        uv = K.project(Pc[front])
        z = Pc[front, 2]
        u, v = np.floor(uv[:, 0]).astype(int), np.floor(uv[:, 1]).astype(int)
        inside = (u >= 0) & (u < K.width) & (v >= 0) & (v < K.height)
        u, v, z = u[inside], v[inside], z[inside]
        seen = np.abs(self.observation.depth_m[v, u] - z) < 0.01  # not hidden behind something nearer
        if seen.sum() < 5:
            return None
        u, v = u[seen], v[seen]
        box = [
            int(1000 * v.min() / K.height),
            int(1000 * u.min() / K.width),
            int(np.ceil(1000 * (v.max() + 1) / K.height)),
            int(np.ceil(1000 * (u.max() + 1) / K.width)),
        ]
        k = int(np.argmin((u - np.median(u)) ** 2 + (v - np.median(v)) ** 2))  # a visible pixel near the middle
        return box, [int(1000 * (v[k] + 0.5) / K.height), int(1000 * (u[k] + 0.5) / K.width)]

    def complete(self, request):
        import json

        from simpact.vlm.protocol import VLMReply

        if request.role != "locate":
            return self.offline.complete(request)
        self.asked += 1
        objs = []
        for n in request.context["objects"]:
            found = self.box(n)
            if found is not None:
                objs.append({"name": n, "box_2d": found[0], "point": found[1]})
        if not objs:
            objs = [{"name": request.context["objects"][0], "box_2d": [0, 0, 1000, 1000], "point": [500, 500]}]
        return VLMReply(text=json.dumps({"objects": objs}), model=self.model)


def perceived_surfaces(ps) -> dict[str, np.ndarray]:
    """Each perceived rigid object's collision surface as simpact simulates it, sampled, in the world frame."""
    import mujoco

    from simpact.sim.mujoco.builder import compile_scene
    from simpact.worlds.bridge.surface import bodies_surface_points

    model, index = compile_scene(ps.scene, include_gripper=False)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    out = {}
    for o in ps.scene.objects:
        b = index.object_body[o.name]
        kids = {b} | {k for k in range(model.nbody) if model.body_parentid[k] == b and k != 0}
        P = bodies_surface_points(model, data, kids, collision=True, spacing_m=0.003)
        out[o.name] = ps.frame.point_to_world(P) if len(P) else P
    return out


def _box_of(P: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Centre of the bounds, the sorted sides of the footprint's minimum-area rectangle, the height."""
    from simpact.perception.segment import min_area_rectangle

    lo, hi = P.min(0), P.max(0)
    _, sides, _, _ = min_area_rectangle(P[:, :2])
    return (lo + hi) / 2, np.sort(np.asarray(sides)), float(hi[2] - lo[2])


def scene_errors(ps, gt: list[dict], queries) -> dict[str, Any]:
    from simpact.perception.accuracy import points_chamfer_m

    surf = perceived_surfaces(ps)
    rows = []
    names = {q.scene_name: q.name for q in queries}
    for q in queries:
        g = next(g for g in gt if g["task_object"] and query_name(g["name"]) == q.name)
        C = _points(g, "collision_points_m")
        c_gt, fp_gt, h_gt = _box_of(C)
        P = surf.get(q.scene_name)
        row: dict[str, Any] = {"object": q.name, "missed": True}
        if P is not None and len(P):
            c, fp, h = _box_of(P)
            err = float(np.linalg.norm(c - c_gt))
            if err <= MATCH_M:
                row = {
                    "object": q.name,
                    "missed": False,
                    "position_error_m": err,
                    "footprint_error_m": float(np.max(np.abs(fp - fp_gt))),
                    "height_error_m": abs(h - h_gt),
                    "chamfer_m": points_chamfer_m(P, C),
                }
        rows.append(row)
    centres = [_box_of(_points(g, "collision_points_m"))[0] for g in gt if len(_points(g, "collision_points_m"))]
    spurious = [
        n
        for n, P in surf.items()
        if n in names and len(P) and min(np.linalg.norm(_box_of(P)[0] - c) for c in centres) > SPURIOUS_M
    ]
    return {"rows": rows, "spurious": spurious}


def _wp(xyz, quat, width, dur):
    from simpact.core.types import Pose, Waypoint

    return Waypoint(
        pose=Pose(position=tuple(float(v) for v in xyz), quat_wxyz=tuple(float(v) for v in quat)),
        gripper_width_m=width,
        duration_s=dur,
    )


def grasp_and_place(ps, manipulated: str, goal: str) -> tuple[list, int]:
    """The fixed plan (table frame) and the index of the waypoint that ends the lift."""
    from simpact.core import geometry as geo
    from simpact.core.scene import DOWNWARD_QUAT_WXYZ

    obj = next(o for o in ps.scene.objects if o.name == manipulated)
    tgt = next(o for o in ps.scene.objects if o.name == goal)
    p = np.asarray(obj.pose.position, float)
    R = geo.quat_to_matrix(np.asarray(obj.pose.quat_wxyz, float))
    yaw = float(np.arctan2(R[1, 0], R[0, 0]))
    sx, sy, h = obj.size_m
    top = p[2] + h / 2
    across = min(sx, sy)
    if across + 0.01 > OPEN_M:  # too wide for the jaws (a bowl): by the rim nearest the robot, across the wall
        r = max(sx, sy) / 2
        toward = -np.asarray(p[:2]) / max(np.linalg.norm(p[:2]), 1e-6)
        grip_xy = p[:2] + toward * (r - 0.012)
        yaw = float(np.arctan2(toward[0], -toward[1]))  # the jaws open along the radius: across the wall
        z = top - 0.02
    else:
        grip_xy = p[:2]
        if sx < sy:  # close the jaws across the narrow side: they open along the TCP's y
            yaw += np.pi / 2
        z = max(top - 0.03, p[2] - h / 2 + 0.012)  # the palm, 4 cm above the TCP, 1 cm clear of the top
    # Pointing down, turned by yaw about world z; the jaws open along the TCP's y, (sin yaw, -cos yaw) in the world.
    q = geo.quat_multiply(geo.yaw_quat(yaw), np.array(DOWNWARD_QUAT_WXYZ))
    g = np.asarray(tgt.pose.position, float)
    drop = g[2] + tgt.size_m[2] / 2 + (z - (p[2] - h / 2)) + 0.04
    plan = [
        _wp((*grip_xy, top + 0.06), q, OPEN_M, 1.5),
        _wp((*grip_xy, z), q, OPEN_M, 1.5),
        _wp((*grip_xy, z), q, 0.0, 1.0),
        _wp((*grip_xy, z + LIFT_M), q, 0.0, 1.5),
        _wp((g[0], g[1], max(drop, z + LIFT_M)), q, 0.0, 2.0),
        _wp((g[0], g[1], drop), q, OPEN_M, 1.0),
        _wp((g[0], g[1], drop + 0.06), q, OPEN_M, 1.0),
    ]
    # A goal at the workspace's edge (LIBERO-Spatial's plate lies up to 6 mm beyond it): over its nearest point.
    ws = ps.observation.workspace
    lo, hi = np.array([ws.x[0], ws.y[0], ws.z[0]]), np.array([ws.x[1], ws.y[1], ws.z[1]])
    plan = [
        w.model_copy(update={"pose": w.pose.model_copy(update={"position": tuple(np.clip(w.pose.position, lo, hi))})})
        for w in plan
    ]
    return plan, 3


def sim_outcome(ps, plan, lift_index: int, manipulated: str, goal: str) -> dict[str, Any]:
    from simpact.sim.factory import make_simulator

    sim = make_simulator(ps.scene)
    try:
        ro = sim.rollout(sim.initial_state(), plan)
    finally:
        sim.close()
    if not ro.ok or len(ro.snapshots) <= lift_index:
        return {"error": f"rollout failed: {ro.failure}"}
    z0 = ro.initial.objects[manipulated].position_m[2]
    lifted = ro.snapshots[lift_index].objects[manipulated].position_m[2] - z0 >= 0.05
    end = np.asarray(ro.final.objects[manipulated].position_m, float)
    tgt = next(o for o in ps.scene.objects if o.name == goal)
    c = np.asarray(tgt.pose.position, float)
    half = np.asarray(tgt.size_m[:2]) / 2
    R = np.asarray(tgt.pose.as_matrix())[:3, :3]
    local = R.T @ (end - c)
    placed = bool(np.all(np.abs(local[:2]) <= half) and end[2] > c[2] - tgt.size_m[2] / 2)
    return {"lifted": bool(lifted), "placed": placed}


def world_outcome(world, ps, plan, lift_index: int, manipulated_bddl: str) -> dict[str, Any]:
    def z_of():
        return float(next(g for g in world.ground_truth() if g["name"] == manipulated_bddl)["position_m"][2])

    z0 = z_of()
    wps = ps.frame.waypoints_to_world(plan)
    first = world.execute(wps[: lift_index + 1])
    if first.failure:
        return {"error": f"world fault: {first.failure}"}
    lifted = z_of() - z0 >= 0.05
    rest = world.execute(wps[lift_index + 1 :])
    v = rest.verdict or world.verdict()
    return {"lifted": bool(lifted), "placed": bool(v.success), "failure": rest.failure}


def run(seeds: list[int], suites=SUITES, tasks: int = 10, plans: bool = True, say=print) -> dict[str, Any]:
    """Every task of ``suites`` (the first ``tasks`` of each) at every seed: the rows printed as they come, then
    the figures (``libero_*`` keys)."""
    import time

    from simpact.perception.pipeline import perceive
    from simpact.worlds import registry

    pos, fp, hgt, cham, grasp_agree, place_agree = [], [], [], [], [], []
    missed = spurious = objects = offline_ok = offline_n = 0
    plan_errors: list[str] = []  # a plan the world could not carry out (or that could not run): not compared
    say(
        f"{'task':22s} {'seed':>4s} {'object':16s} {'pos mm':>7s} {'fp mm':>6s} {'h mm':>6s} {'chamf mm':>8s} "
        f"{'grasp sim/world':>15s} {'place sim/world':>15s} {'s':>5s}"
    )
    for suite in suites:
        for i in range(tasks):
            task = f"{suite}/{i}"
            world = registry.make(f"libero:{task}", seed=seeds[0])
            try:
                for seed in seeds:
                    t0 = time.perf_counter()
                    world.reset(seed)
                    obs, gt = world.observe(), world.ground_truth(surface=True)
                    queries = task_queries(gt)
                    try:
                        ps = perceive(obs, TruthLocator(obs, gt), queries=queries)
                        res = scene_errors(ps, gt, queries)
                    except Exception as exc:  # noqa: BLE001 - a failed perception is a row: every object missed
                        ps, res = None, {"rows": [{"object": q.name, "missed": True} for q in queries], "spurious": []}
                        say(f"{task:22s} {seed:4d} perception failed: {type(exc).__name__}: {str(exc)[:100]}")
                    try:  # the offline stand-in's grounding, on its own
                        off = perceive(obs, None, queries=queries)
                        off_rows = scene_errors(off, gt, queries)["rows"]
                        offline_ok += sum(1 for r in off_rows if not r["missed"] and r["position_error_m"] < 0.03)
                    except Exception:  # noqa: BLE001
                        pass
                    offline_n += len(queries)
                    spurious += len(res["spurious"])
                    outcome = {}
                    if plans and ps is not None and not any(r["missed"] for r in res["rows"]):
                        outcome = _plans(world, ps, gt, queries)
                    for k, r in enumerate(res["rows"]):
                        objects += 1
                        if r["missed"]:
                            missed += 1
                            cells = f"{'-':>7s} {'-':>6s} {'-':>6s} {'-':>8s}"
                        else:
                            pos.append(r["position_error_m"])
                            fp.append(r["footprint_error_m"])
                            hgt.append(r["height_error_m"])
                            cham.append(r["chamfer_m"])
                            cells = (
                                f"{r['position_error_m'] * 1e3:7.1f} {r['footprint_error_m'] * 1e3:6.1f} "
                                f"{r['height_error_m'] * 1e3:6.1f} {r['chamfer_m'] * 1e3:8.1f}"
                            )
                        g = p = ""
                        if k == 0 and outcome:
                            if "error" in outcome:
                                g = outcome["error"][:15]
                                plan_errors.append(f"{task} {seed}: {outcome['error']}")
                            else:
                                g = f"{outcome['sim']['lifted']!s:>5s}/{outcome['world']['lifted']!s:5s}"
                                p = f"{outcome['sim']['placed']!s:>5s}/{outcome['world']['placed']!s:5s}"
                                grasp_agree.append(outcome["sim"]["lifted"] == outcome["world"]["lifted"])
                                place_agree.append(outcome["sim"]["placed"] == outcome["world"]["placed"])
                        say(
                            f"{task:22s} {seed:4d} {r['object'][:16]:16s} {cells} {g:>15s} {p:>15s} "
                            f"{time.perf_counter() - t0:5.1f}",
                        )
            finally:
                world.close()
    return {
        "libero_scenes": len(suites) * tasks * len(seeds),
        "libero_objects": objects,
        "libero_position_error_m_median": float(np.median(pos)) if pos else None,
        "libero_position_error_m_worst": float(np.max(pos)) if pos else None,
        "libero_footprint_error_m_median": float(np.median(fp)) if fp else None,
        "libero_height_error_m_median": float(np.median(hgt)) if hgt else None,
        "libero_chamfer_m_median": float(np.median(cham)) if cham else None,
        "libero_chamfer_m_worst": float(np.max(cham)) if cham else None,
        "libero_missed": missed,
        "libero_spurious": spurious,
        "libero_grasp_agreement": float(np.mean(grasp_agree)) if grasp_agree else None,
        "libero_place_agreement": float(np.mean(place_agree)) if place_agree else None,
        "libero_plans": len(grasp_agree),
        "libero_plan_errors": len(plan_errors),
        "libero_plan_error_examples": plan_errors[:5],
        "libero_offline_grounding": offline_ok / offline_n if offline_n else None,
        "libero_q1_and_locate": "given: task objects' names and shapes; locate from ground truth (see _libero.py)",
    }


def _plans(world, ps, gt, queries) -> dict[str, Any]:
    manipulated, goal = queries[0], queries[1]
    try:
        plan, lift = grasp_and_place(ps, manipulated.scene_name, goal.scene_name)
        sim = sim_outcome(ps, plan, lift, manipulated.scene_name, goal.scene_name)
        if "error" in sim:
            return {"error": sim["error"]}
        bddl = next(g["name"] for g in gt if g["task_object"] and query_name(g["name"]) == manipulated.name)
        real = world_outcome(world, ps, plan, lift, bddl)
        if "error" in real:
            return {"error": real["error"]}
        return {"sim": sim, "world": real}
    except Exception as exc:  # noqa: BLE001 - a plan that cannot run is a row, not the end of the benchmark
        return {"error": f"{type(exc).__name__}: {exc}"}
