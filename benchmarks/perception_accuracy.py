"""Perception accuracy over lab observations of every registered lab task.

For each task and seed: ``world.observe()`` -> ``perceive`` (offline Q1-Q5) -> matched against
``world.ground_truth()`` by :func:`simpact.perception.accuracy.compare` (position, yaw modulo symmetry, size,
deformables' particle volume, rope centreline and free end), plus the distractors that entered the scene and the
seconds per observation. Seeds 0-99 are for development; the default 100-119 are for evaluation only.

    PYTHONPATH=src python benchmarks/perception_accuracy.py [--seeds 100-119] [--tasks a,b] [--overlays DIR]

The last line is one JSON object: per task, position_error_m_median, yaw_error_deg_median,
size_error_rel_median, volume_error_rel_median (deformables), seconds_per_observation and counts.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np


def parse_seeds(text: str) -> list[int]:
    """'100-119' or '0,3,5' or '0-4,9' to a list of seeds."""
    out: list[int] = []
    for part in text.split(","):
        lo, _, hi = part.strip().partition("-")
        out += list(range(int(lo), int(hi or lo) + 1))
    return out


def _med(v: list[float]) -> float | None:
    return float(np.median(v)) if v else None


def run_task(task: str, seeds: list[int], overlays: str | None) -> dict:
    from simpact.lab import make
    from simpact.perception.accuracy import compare
    from simpact.perception.pipeline import perceive, write_scene_dir

    acc: dict[str, list[float]] = {
        k: [] for k in ("position_m", "yaw_deg", "size_rel", "volume_rel", "centreline_m", "free_end_m")
    }
    secs, missing, distract, failures, n_obj = [], 0, 0, 0, 0
    for seed in seeds:
        with make(task, seed) as world:
            obs = world.observe()
            truth = world.ground_truth()
            others = {
                o.name: world.object_pose(o.name).position[:2]
                for o in world.scene.objects
                if o.name not in world.task_objects
            }
        t = time.perf_counter()
        try:
            p = perceive(obs)
        except Exception as exc:  # a failed perception counts every task object as missed
            failures += 1
            missing += len(truth)
            print(f"  {task} seed {seed}: perception failed: {exc}", file=sys.stderr)
            continue
        secs.append(time.perf_counter() - t)
        if overlays and seed == seeds[0]:
            write_scene_dir(p, f"{overlays}/{task}_seed{seed}")
        r = compare(p.scene, truth, others, p.rope_free_end)
        distract += len(r.distractors_in_scene)
        for e in r.objects:
            n_obj += 1
            if e.perceived is None:
                missing += 1
                continue
            for k in acc:
                v = getattr(e, k)
                if v is not None:
                    acc[k].append(abs(v))
    return {
        "position_error_m_median": _med(acc["position_m"]),
        "yaw_error_deg_median": _med(acc["yaw_deg"]),
        "size_error_rel_median": _med(acc["size_rel"]),
        "volume_error_rel_median": _med(acc["volume_rel"]),
        "rope_centreline_error_m_median": _med(acc["centreline_m"]),
        "rope_free_end_error_m_median": _med(acc["free_end_m"]),
        "position_error_m_p90": float(np.percentile(acc["position_m"], 90)) if acc["position_m"] else None,
        "seconds_per_observation": _med(secs),
        "objects": n_obj,
        "objects_missing": missing,
        "distractors_in_scene": distract,
        "perception_failures": failures,
        "seeds": len(seeds),
    }


def main() -> int:
    from simpact.lab import names

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="100-119", help="e.g. 100-119 (evaluation) or 0-19 (development)")
    ap.add_argument("--tasks", default="", help="comma-separated lab task names (default: every registered task)")
    ap.add_argument("--overlays", default=None, help="write the first seed's scene directory per task here")
    args = ap.parse_args()
    seeds = parse_seeds(args.seeds)
    tasks = [t for t in args.tasks.split(",") if t] or names()
    results = {}
    head = (
        f"{'task':20s} {'pos_m':>8s} {'pos_p90':>8s} {'yaw_deg':>8s} {'size_rel':>8s} {'vol_rel':>8s} "
        f"{'rope_m':>8s} {'end_m':>8s} {'s/obs':>6s} {'miss':>5s} {'distr':>5s}"
    )
    rows = []
    for task in tasks:
        r = results[task] = run_task(task, seeds, args.overlays)

        def f(v):
            return f"{v:8.4f}" if v is not None else f"{'-':>8s}"

        rows.append(
            f"{task:20s} {f(r['position_error_m_median'])} {f(r['position_error_m_p90'])} "
            f"{f(r['yaw_error_deg_median'])} {f(r['size_error_rel_median'])} {f(r['volume_error_rel_median'])} "
            f"{f(r['rope_centreline_error_m_median'])} {f(r['rope_free_end_error_m_median'])} "
            f"{r['seconds_per_observation'] or 0:6.2f} {r['objects_missing']:5d} {r['distractors_in_scene']:5d}"
        )
    print(f"perception accuracy, seeds {args.seeds} ({len(seeds)} per task)")
    print(head)
    print("\n".join(rows))
    print(json.dumps(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
