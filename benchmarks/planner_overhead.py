"""Planner overhead and parallel rollout time on the carton scene.

1. K = 10 rigid rollouts (distinct pushes, 512x384 screenshots at every snapshot) through the planner's rollout
   runner: in-process, and in a process pool (cold: pool start included; warm: the pool already up).
2. A whole `plan()` run (K = 10, K_max = 13, run directory on) with a zero-latency fake VLM, the worst case for
   the overhead share: overhead = total - perception - VLM time - rollout time.

Prints a table, then one JSON object as the last line.
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))


def main() -> dict:
    from planning.helpers import RoleBackend, carton_scene, judge_from_state, observation_of, opt_push, push

    from simpact.actions.action2pose import action_to_waypoints
    from simpact.actions.parse import parse_proposals
    from simpact.planning import PlannerConfig, plan
    from simpact.planning.rollouts import RolloutRunner, default_workers, shutdown_pools
    from simpact.sim.protocol import RecordOptions

    scene = carton_scene()
    obs = observation_of(scene)
    jobs = []
    for i in range(10):
        p = parse_proposals({"action_proposals": [push(0.12 + 0.01 * i, 0.1 + 0.005 * i)]}).action_proposals[0]
        jobs.append(action_to_waypoints(p.action_sequence, obs.gripper, workspace=obs.workspace))
    rec = RecordOptions(width=512, height=384)
    figures: dict[str, float] = {}
    r = RolloutRunner(scene, rec, workers=0)
    t = time.perf_counter()
    r.run_many(jobs)
    figures["k10_in_process_s"] = time.perf_counter() - t
    shutdown_pools()
    w = default_workers()
    for label in ("cold", "warm"):
        r = RolloutRunner(scene, rec, workers=w)
        t = time.perf_counter()
        r.run_many(jobs)
        figures[f"k10_pool{w}_{label}_s"] = time.perf_counter() - t
    scores = iter([0.1 * i for i in range(100)])
    be = RoleBackend(
        {
            "sample": lambda q, n: json.dumps(
                {
                    "action_proposals": [
                        push(0.12 + 0.01 * q.context["call_index"], 0.12),
                        push(0.21, 0.1 + 0.01 * q.context["call_index"]),
                    ]
                }
            ),
            "optimize": lambda q, n: json.dumps({"action_proposals": [opt_push(0.22, 0.03 + 0.005 * n)]}),
            "judge": lambda q, n: json.dumps({"reasoning": "no", "success": False, "score": next(scores)}),
        }
    )
    del judge_from_state
    with tempfile.TemporaryDirectory() as d:
        res = plan(obs, vlm=be, config=PlannerConfig(), scene=scene, run_dir=Path(d) / "run")
    s = res.seconds
    figures.update({f"plan_{k}_s": v for k, v in s.items()})
    figures["plan_overhead_fraction"] = s["overhead"] / s["total"]
    figures["plan_vlm_calls"] = res.vlm_calls
    figures["plan_rollouts"] = res.rollouts
    figures["workers"] = w
    print(f"{'figure':34s} value")
    for k, v in figures.items():
        print(f"{k:34s} {v:.3f}" if isinstance(v, float) else f"{k:34s} {v}")
    return {k: round(v, 4) if isinstance(v, float) else v for k, v in figures.items()}


if __name__ == "__main__":
    print(json.dumps(main()))
