"""Third-party benchmark worlds: perception against the benchmark's ground truth, and sim-versus-world agreement.

For each installed benchmark (Meta-World, ManiSkill 3, LIBERO; run ``simpact worlds install NAME`` first) and
seed:

1. **Perception**: ``world.observe()`` -> ``perceive`` (Q1 from the default backend, as the loop without a key)
   -> each ground-truth task object matched to the nearest perceived object (within 3 cm, centre to centre,
   in the world frame): position error, size error (height and the sorted footprint extents), missed ground-truth
   objects and spurious perceived ones.
2. **Sim versus world**: fixed plans anchored at the *perceived* object (a push 10 cm forward, a pick and lift
   by 10 cm), rolled out in simpact's simulation of the perceived scene and executed in the benchmark world; the
   object's final positions compared (both in the world frame).

LIBERO (``--worlds libero``) covers LIBERO-Object and LIBERO-Spatial, all 10 tasks of each at the seeds given (seed
``s`` is the task's initial state ``s % 50``: 100-104 are its first five), per task object with the Chamfer distance
to LIBERO's collision surface and fixed grasp-and-place plans in both simulations; ``benchmarks/_libero.py`` says
what perception is given there (the task objects' names, and boxes located from the ground truth).

Seeds: the default 100-104 are evaluation seeds (nothing is tuned on them); 0-99 are for development.

    python benchmarks/worlds.py [--worlds metaworld,maniskill,libero] [--seeds 100-104] [--no-plans]

Prints a table, then one JSON object (``metaworld_position_error_m_median``, ``..._worst``,
``..._size_error_m_median``, ``..._missed``, ``..._spurious``, ``..._push_agreement_m_max``, ...) as the last line.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

# Which tasks each benchmark measures, and which fixed plans run where.
PERCEPTION_TASKS = {
    "metaworld": ("push", "push-wall", "sweep-into", "pick-place"),
    "maniskill": ("PushCube-v1", "StackCube-v1", "LiftPegUpright-v1"),
}
PLAN_TASKS = {
    "metaworld": {"push": "push", "lift": "pick-place"},
    "maniskill": {"push": "PushCube-v1", "lift": "PushCube-v1"},
}
MATCH_M = 0.03


def _footprint_and_height(size, quat_wxyz) -> tuple[np.ndarray, float]:
    """Sorted horizontal extents and the vertical extent of an object of full ``size`` at ``quat``."""
    from simpact.core import geometry as geo

    R = geo.quat_to_matrix(np.asarray(quat_wxyz, float))
    up = int(np.argmax(np.abs(R[2, :])))  # the object axis nearest world z
    s = np.asarray(size, float)
    return np.sort(np.delete(s, up)), float(s[up])


def perception_errors(ps, gt: list[dict]) -> dict:
    """Match ground truth to the perceived scene (world frame) and measure the errors."""
    perceived = []
    for o in ps.scene.objects:
        pose_w = ps.frame.pose_to_world(o.pose)
        perceived.append((o.name, np.asarray(pose_w.position), o.size_m, pose_w.quat_wxyz))
    rows, used = [], set()
    for g in gt:
        p_gt = np.asarray(g["position_m"], float)
        best = min(
            ((float(np.linalg.norm(p - p_gt)), i) for i, (_, p, _, _) in enumerate(perceived) if i not in used),
            default=(np.inf, None),
        )
        if best[1] is None or best[0] > MATCH_M:
            rows.append({"object": g["name"], "matched": None, "position_error_m": None, "size_error_m": None})
            continue
        used.add(best[1])
        name, _, size, quat = perceived[best[1]]
        fp_gt, h_gt = _footprint_and_height(g["size_m"], g["quat_wxyz"])
        fp, h = _footprint_and_height(size, quat)
        size_err = float(max(np.max(np.abs(fp - fp_gt)), abs(h - h_gt)))
        rows.append({"object": g["name"], "matched": name, "position_error_m": best[0], "size_error_m": size_err})
    spurious = [perceived[i][0] for i in range(len(perceived)) if i not in used]
    return {"rows": rows, "spurious": spurious}


def fixed_plan(kind: str, ps, obs_table) -> list:
    """A push 10 cm forward (+x of the planning frame) or a pick and lift by 10 cm, anchored at the perceived
    manipulated object, with the gripper's current orientation throughout."""
    from simpact.core.types import Pose, Waypoint

    obj = ps.scene.objects[0]
    q = obs_table.gripper.pose.quat_wxyz
    p = np.asarray(obj.pose.position, float)
    fp, h = _footprint_and_height(obj.size_m, obj.pose.quat_wxyz)
    half_depth = float(fp.max()) / 2

    def wp(xyz, width, dur):
        return Waypoint(
            pose=Pose(position=tuple(float(v) for v in xyz), quat_wxyz=q), gripper_width_m=width, duration_s=dur
        )

    if kind == "push":
        z = min(0.4 * h, 0.02) + 0.005
        back = p[0] - half_depth - 0.03
        return [
            wp((back, p[1], h + 0.06), 0.0, 1.5),
            wp((back, p[1], z), 0.0, 1.0),
            wp((p[0] + 0.10 - half_depth - 0.012, p[1], z), 0.0, 2.5),
            wp((p[0] + 0.03, p[1], h + 0.08), 0.0, 1.0),
        ]
    z = max(h / 2, 0.012)
    return [
        wp((p[0], p[1], h + 0.06), 0.09, 1.5),
        wp((p[0], p[1], z), 0.09, 1.5),
        wp((p[0], p[1], z), 0.0, 1.5),
        wp((p[0], p[1], z + 0.10), 0.0, 2.0),
    ]


def agreement(world, kind: str, seed: int) -> dict:
    from simpact.perception.pipeline import perceive
    from simpact.sim.factory import make_simulator

    world.reset(seed)
    obs = world.observe()
    ps = perceive(obs)
    if not ps.scene.objects:
        return {"error": "nothing perceived"}
    name = ps.scene.objects[0].name
    plan = fixed_plan(kind, ps, ps.observation)
    sim = make_simulator(ps.scene)
    ro = sim.rollout(sim.initial_state(), plan)
    sim.close()
    sim_end = ps.frame.point_to_world(ro.snapshots[-1].objects[name].position_m) if ro.snapshots else None
    start = np.asarray(world.ground_truth()[0]["position_m"], float)
    ex = world.execute(ps.frame.waypoints_to_world(plan))
    end = np.asarray(world.ground_truth()[0]["position_m"], float)
    if sim_end is None or not ro.ok:
        return {"error": f"rollout failed: {ro.failure}"}
    return {
        "world_moved_m": float(np.linalg.norm(end - start)),
        "sim_moved_m": float(
            np.linalg.norm(np.asarray(sim_end) - ps.frame.point_to_world(ro.initial.objects[name].position_m))
        ),
        "agreement_m": float(np.linalg.norm(np.asarray(sim_end) - end)),
        "failure": ex.failure,
    }


def main() -> dict:
    from simpact.bench.spec import parse_seeds
    from simpact.perception.pipeline import perceive
    from simpact.worlds import registry
    from simpact.worlds.bridge import venvs

    ap = argparse.ArgumentParser()
    ap.add_argument("--worlds", default="metaworld,maniskill")
    ap.add_argument("--seeds", default="100-104")
    ap.add_argument("--libero-tasks", type=int, default=10, help="the first N tasks of LIBERO-Object and -Spatial")
    ap.add_argument("--no-plans", action="store_true", help="perception only")
    a = ap.parse_args()
    seeds = parse_seeds(a.seeds)
    out: dict = {"seeds": a.seeds}
    print(
        f"{'world':10s} {'task':18s} {'seed':>4s} {'object':8s} {'matched':14s} {'pos mm':>7s} {'size mm':>7s} "
        f"{'spurious':>8s} {'s':>5s}"
    )
    for wname in [w for w in a.worlds.split(",") if w]:
        if not venvs.installed(wname):
            print(f"{wname}: not installed (simpact worlds install {wname}); skipped")
            out[f"{wname}_skipped"] = True
            continue
        if wname == "libero":  # its own rows: per task object, with the Chamfer distance and the fixed plans
            import _libero

            out.update(_libero.run(seeds, tasks=a.libero_tasks, plans=not a.no_plans))
            continue
        pos, size, missed, spurious = [], [], 0, 0
        for task in PERCEPTION_TASKS[wname]:
            world = registry.make(f"{wname}:{task}", seed=seeds[0])
            for seed in seeds:
                t0 = time.perf_counter()
                world.reset(seed)  # one bridge process per task: building ManiSkill's env costs 20 s or more
                obs, gt = world.observe(), world.ground_truth()
                try:
                    res = perception_errors(perceive(obs), gt)
                except Exception as exc:  # noqa: BLE001 - a failed perception is a row (every object missed)
                    res = {
                        "rows": [
                            {
                                "object": g["name"],
                                "matched": f"ERROR {type(exc).__name__}",
                                "position_error_m": None,
                                "size_error_m": None,
                            }
                            for g in gt
                        ],
                        "spurious": [],
                    }
                dt = time.perf_counter() - t0
                spurious += len(res["spurious"])
                for r in res["rows"]:
                    if r["position_error_m"] is None:
                        missed += 1
                    else:
                        pos.append(r["position_error_m"])
                        size.append(r["size_error_m"])
                    pe = "-" if r["position_error_m"] is None else f"{r['position_error_m'] * 1e3:.1f}"
                    se = "-" if r["size_error_m"] is None else f"{r['size_error_m'] * 1e3:.1f}"
                    print(
                        f"{wname:10s} {task:18s} {seed:4d} {r['object']:8s} {str(r['matched'])[:14]:14s} {pe:>7s} "
                        f"{se:>7s} {len(res['spurious']):8d} {dt:5.1f}",
                        flush=True,
                    )
            world.close()
        out.update(
            {
                f"{wname}_position_error_m_median": float(np.median(pos)) if pos else None,
                f"{wname}_position_error_m_worst": float(np.max(pos)) if pos else None,
                f"{wname}_size_error_m_median": float(np.median(size)) if size else None,
                f"{wname}_size_error_m_worst": float(np.max(size)) if size else None,
                f"{wname}_objects": len(pos) + missed,
                f"{wname}_missed": missed,
                f"{wname}_spurious": spurious,
            }
        )
        for kind, task in PLAN_TASKS[wname].items():
            errs = []
            world = registry.make(f"{wname}:{task}", seed=seeds[0])
            for seed in seeds:
                try:
                    r = agreement(world, kind, seed)
                except Exception as exc:  # noqa: BLE001
                    r = {"error": f"{type(exc).__name__}: {exc}"[:120]}
                if "error" in r:
                    print(f"{wname:10s} {kind + ' plan':18s} {seed:4d} error: {r['error']}")
                    continue
                errs.append(r["agreement_m"])
                print(
                    f"{wname:10s} {kind + ' plan':18s} {seed:4d} world moved {r['world_moved_m'] * 100:5.1f} cm, "
                    f"sim {r['sim_moved_m'] * 100:5.1f} cm, final positions {r['agreement_m'] * 100:5.2f} cm apart"
                    + (f" (world fault: {r['failure']})" if r["failure"] else ""),
                    flush=True,
                )
            world.close()
            out[f"{wname}_{kind}_agreement_m_mean"] = float(np.mean(errs)) if errs else None
            out[f"{wname}_{kind}_agreement_m_max"] = float(np.max(errs)) if errs else None
            out[f"{wname}_{kind}_plans"] = len(errs)
    return out


if __name__ == "__main__":
    print(json.dumps(main()))
