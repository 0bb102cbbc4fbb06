"""Perception accuracy over lab observations of the seven tasks.

Per task object: position error (m), yaw error (deg, modulo the shape's symmetry), size error (relative, sizes
compared sorted over the footprint so a box's x/y labels do not matter), volume error of deformables' particle
sets; plus seconds per observation. Seeds 0-99 are for development; 100+ for evaluation only.

    PYTHONPATH=src python benchmarks/perception_accuracy.py --seeds 100-119

Needs ``simpact.lab`` (``registry.make(task, seed)`` -> world with ``observe()``, ``ground_truth()`` and
``task_objects``). The last line is one JSON object: per task, position_error_m_median, yaw_error_deg_median,
size_error_rel_median, seconds_per_observation.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import time

import numpy as np

TASKS = ("push_carton", "stack_bowls", "pivot_box", "rope_u", "squeeze_dough", "avoid_obstacle", "sweep_beans")


def _yaw_err(a: float, b: float, period: float) -> float:
    return float(abs((np.degrees(a - b) + period / 2) % period - period / 2))


def _slug(s: str) -> str:
    return re.sub(r"[^a-z0-9\-]+", "_", s.lower()).strip("_")


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", default="0-4")
    ap.add_argument("--tasks", default=",".join(TASKS))
    args = ap.parse_args()
    lo, _, hi = args.seeds.partition("-")
    seeds = range(int(lo), int(hi or lo) + 1)
    try:
        from simpact.lab import registry
    except ImportError:
        print("simpact.lab is not available yet: nothing to measure")
        print(json.dumps({"error": "simpact.lab missing"}))
        return 0
    from simpact.core import geometry as geo
    from simpact.perception.pipeline import perceive

    tasks = [t for t in args.tasks.split(",") if t]
    if hasattr(registry, "names"):
        tasks = [t for t in tasks if t in set(registry.names())] or list(registry.names())
    results = {}
    print(f"{'task':16s} {'pos_m':>8s} {'yaw_deg':>8s} {'size_rel':>8s} {'vol_rel':>8s} {'s/obs':>6s}")
    for task in tasks:
        pos, yaw, size, vol, secs, missing = [], [], [], [], [], 0
        for seed in seeds:
            world = registry.make(task, seed)
            obs = world.observe()
            gt = world.ground_truth()
            t = time.perf_counter()
            p = perceive(obs)
            secs.append(time.perf_counter() - t)
            found = {o.name: o for o in p.scene.objects}
            found_d = {d.name: d for d in p.scene.deformables}
            for name in world.task_objects:
                g = gt[name]
                key = _slug(name)
                if key in found:
                    o = found[key]
                    pos.append(float(np.linalg.norm(np.array(o.pose.position) - np.array(g["pose"].position))))
                    gs = np.array(g["size_m"], float)
                    es = np.array(o.size_m, float)
                    size.append(float(np.median(np.abs(np.r_[np.sort(es[:2]), es[2]] /
                                                       np.r_[np.sort(gs[:2]), gs[2]] - 1))))
                    if g["shape"] == "box" and o.shape in ("box", "mesh"):
                        y_est = geo.quat_to_rpy(np.array(o.pose.quat_wxyz))[2]
                        y_gt = geo.quat_to_rpy(np.array(g["pose"].quat_wxyz))[2]
                        yaw.append(_yaw_err(y_est, y_gt, 90.0 if abs(gs[0] - gs[1]) < 1e-3 else 180.0))
                elif key in found_d:
                    d = found_d[key]
                    pos.append(float(np.linalg.norm(d.points.mean(0)[:2] - np.array(g["pose"].position)[:2])))
                    if "volume_m3" in g and d.solver == "mpm":
                        vol.append(abs(len(d.points) * (2 * d.radius_m) ** 3 / g["volume_m3"] - 1))
                else:
                    missing += 1
        med = lambda v: float(np.median(v)) if v else None  # noqa: E731
        results[task] = {"position_error_m_median": med(pos), "yaw_error_deg_median": med(yaw),
                         "size_error_rel_median": med(size), "volume_error_rel_median": med(vol),
                         "seconds_per_observation": med(secs), "objects_missing": missing}
        r = results[task]
        fmt = lambda v: f"{v:8.4f}" if v is not None else f"{'-':>8s}"  # noqa: E731
        print(f"{task:16s} {fmt(r['position_error_m_median'])} {fmt(r['yaw_error_deg_median'])} "
              f"{fmt(r['size_error_rel_median'])} {fmt(r['volume_error_rel_median'])} {r['seconds_per_observation']:6.2f}")
    print(json.dumps(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
