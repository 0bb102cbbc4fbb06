"""Algorithm 1 with the offline backend on lab worlds (dev seeds 0-99 only), rolled out in the planner's MuJoCo.

Perception is replaced by ground truth (``lab.make(task, seed).scene``, task objects only): this measures the
offline backend's proposals, judge and local search, not perception. Success is the lab's verdict on
executing the chosen plan's waypoints. Usage: python benchmarks/offline_algorithm1.py [TASK] [SEED0] [N]
"""

from __future__ import annotations

import json
import sys
import time

from simpact.actions.action2pose import action_to_waypoints
from simpact.core.types import GripperState
from simpact.errors import ActionError
from simpact.lab.registry import make
from simpact.offline.backend import OfflineBackend
from simpact.planning.context import rollout_entry, scene_context
from simpact.sim.mujoco.simulator import MujocoSimulator
from simpact.sim.protocol import RecordOptions
from simpact.vlm.protocol import VLMRequest
from simpact.vlm.schemas import to_proposal_set

ROLES = {
    "non_toppling_push": {
        "white_carton": "target",
        "carton_1": "reference",
        "carton_2": "reference",
        "carton_3": "reference",
    }
}


def run(task: str, seed: int, k: int = 10, k_max: int = 13) -> dict:
    world = make(task, seed)
    names = list(world.task_objects)
    scene = world.scene
    scene = scene.model_copy(
        update={
            "objects": tuple(o for o in scene.objects if o.name in names),
            "deformables": tuple(d for d in scene.deformables if d.name in names),
        }
    )
    sctx = scene_context(scene, roles=ROLES.get(task))  # the planner's own context builder
    vlm = OfflineBackend()
    sim = MujocoSimulator(world.scene)  # distractors stay in the simulation, out of the context
    s0 = sim.initial_state()
    start = GripperState(pose=scene.gripper.start, width_m=scene.gripper.start_width_m)
    rec = RecordOptions(screenshots=False)
    entries, plans = [], []

    def simulate(prop: dict) -> tuple[dict, bool]:
        proposal = to_proposal_set({"action_proposals": [prop]}).action_proposals[0]
        try:
            wps = action_to_waypoints(proposal.action_sequence, start, workspace=scene.workspace)
        except ActionError as exc:
            e = rollout_entry(len(entries), proposal, None, scene, error=str(exc))
            entries.append(e)
            plans.append(None)
            return e, False
        e = rollout_entry(len(entries), proposal, sim.rollout(s0, wps, rec), scene)
        j = vlm.complete(
            VLMRequest("judge", "", "", context={"instruction": world.instruction, "scene": sctx, "rollout": e})
        ).text
        e["verdict"] = json.loads(j)
        entries.append(e)
        plans.append(wps)
        return e, e["verdict"]["success"]

    done = None
    for call in range(2):
        rep = vlm.complete(
            VLMRequest(
                "sample",
                "",
                "",
                context={
                    "instruction": world.instruction,
                    "scene": sctx,
                    "n_proposals": k // 2,
                    "call_index": call,
                    "seed": seed,
                },
            )
        )
        for prop in json.loads(rep.text)["action_proposals"]:
            e, ok = simulate(prop)
            if ok and done is None:
                done = e["index"]
    it = 0
    while done is None and len(entries) < k_max:
        rep = vlm.complete(
            VLMRequest(
                "optimize",
                "",
                "",
                context={
                    "instruction": world.instruction,
                    "scene": sctx,
                    "rollouts": entries,
                    "iteration": it,
                    "seed": seed,
                },
            )
        )
        e, ok = simulate(json.loads(rep.text)["action_proposals"][0])
        it += 1
        if ok:
            done = e["index"]
    if done is None:
        sel = json.loads(
            vlm.complete(
                VLMRequest(
                    "select", "", "", context={"instruction": world.instruction, "scene": sctx, "rollouts": entries}
                )
            ).text
        )
        done = sel["best_index"]
    sim.close()
    wps = plans[done]
    ex = world.execute(wps) if wps is not None else None
    return {
        "seed": seed,
        "sim_success_index": done,
        "rollouts": len(entries),
        "lab_success": bool(ex.verdict.success) if ex else False,
        "lab_reason": ex.verdict.reason if ex else "none",
    }


def main() -> None:
    task = sys.argv[1] if len(sys.argv) > 1 else "non_toppling_push"
    s0 = int(sys.argv[2]) if len(sys.argv) > 2 else 0
    n = int(sys.argv[3]) if len(sys.argv) > 3 else 10
    assert 0 <= s0 and s0 + n <= 100, "tuning uses development seeds 0-99 only"
    t = time.perf_counter()
    rows = [run(task, s) for s in range(s0, s0 + n)]
    print(f"{'seed':>4} {'rollouts':>8} {'chosen':>6} {'lab':>5}  reason")
    for r in rows:
        print(
            f"{r['seed']:>4} {r['rollouts']:>8} {r['sim_success_index']:>6} {str(r['lab_success']):>5}  "
            f"{r['lab_reason']}"
        )
    wins = sum(r["lab_success"] for r in rows)
    print(
        json.dumps(
            {
                "task": task,
                "seeds": [s0, s0 + n - 1],
                "lab_successes": wins,
                "n": n,
                "mean_rollouts": sum(r["rollouts"] for r in rows) / n,
                "seconds": round(time.perf_counter() - t, 1),
            }
        )
    )


if __name__ == "__main__":
    main()
