"""`simpact demo` success over lab seeds (default: the evaluation seeds 100-109) for the given tasks.

Usage: python benchmarks/demo_success.py [--vlm offline] [--seeds 100-109] [--move X,Y,Z[,YAW_DEG]] TASK [TASK ...]
``--move`` runs every demo in a moved world frame (simpact.worlds.moved): the frame test.
Prints one row per run, then one JSON object (successes per task, mean seconds) as the last line. A run whose world
faulted (the lab's ground-truth simulation diverged) is a failure and is also counted under ``world_faults``: it
measures the lab, not the planner.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time


def main() -> dict:
    from simpact.lab.registry import make_world
    from simpact.planning.replan import ReplanConfig, demo_summary, plan_and_execute
    from simpact.vlm.registry import get

    ap = argparse.ArgumentParser()
    ap.add_argument("tasks", nargs="+")
    ap.add_argument("--vlm", default="offline")
    ap.add_argument("--seeds", default="100-109")
    ap.add_argument("--move", default=None, help="x,y,z[,yaw_deg]: plan and execute in a moved world frame")
    a = ap.parse_args()
    lo, hi = (int(v) for v in a.seeds.split("-"))
    out: dict = {}
    print(f"{'task':20s} {'seed':>4s} {'success':>7s} {'attempts':>8s} {'calls':>5s} {'rollouts':>8s} {'seconds':>7s}")
    for task in a.tasks:
        wins, secs, faults = 0, [], 0
        for seed in range(lo, hi + 1):
            t = time.perf_counter()
            with tempfile.TemporaryDirectory() as d, make_world(task, seed=seed, move=a.move) as world:
                try:
                    s = demo_summary(plan_and_execute(world, get(a.vlm), ReplanConfig(), run_dir=d))
                except Exception as exc:  # noqa: BLE001 - a failed run is a row, not the end of the benchmark
                    s = {"success": False, "attempts": 0, "vlm_calls": 0, "rollouts": 0, "error": str(exc)[:80]}
            secs.append(time.perf_counter() - t)
            wins += bool(s["success"])
            fault = any(str(n).startswith("execution failed") for n in s.get("attempt_notes", []))
            faults += fault
            print(
                f"{task:20s} {seed:4d} {str(s['success']):>7s} {s['attempts']:8d} {s['vlm_calls']:5d} "
                f"{s['rollouts']:8d} {secs[-1]:7.1f} {'world fault' if fault else ''}{s.get('error', '')}",
                flush=True,
            )
        out[task] = {
            "successes": wins,
            "runs": hi - lo + 1,
            "world_faults": faults,
            "mean_seconds": round(sum(secs) / len(secs), 2),
            "move": a.move,
        }
    return out


if __name__ == "__main__":
    print(json.dumps(main()))
