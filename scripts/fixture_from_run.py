#!/usr/bin/env python3
"""Turn a recorded `simpact demo` run into a replay fixture (tests/fixtures/hand_answered/NAME/).

    simpact demo --world W --seed S --vlm manual --vlm-option directory=DIR --record T.jsonl \\
        --k 4 --k-max 6 --attempts 2 --out RUN
    python3 scripts/fixture_from_run.py RUN T.jsonl tests/fixtures/hand_answered/NAME --world W --seed S

Copies the run's first observation and the transcript, and writes ``expected.json``: the world, seed and planner
settings, what the first plan gave (success, chosen index, waypoints to 0.1 mm) and what the whole loop gave
(the demo summary). The fixture's README (who answered, how, what was confusing) is written by hand.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("run", type=Path)
    p.add_argument("transcript", type=Path)
    p.add_argument("fixture", type=Path)
    p.add_argument("--world", required=True)
    p.add_argument("--seed", type=int, required=True)
    p.add_argument("--k", type=int, default=4)
    p.add_argument("--k-max", type=int, default=6)
    p.add_argument("--attempts", type=int, default=2)
    p.add_argument("--slow", action="store_true", help="the first plan replays in the slow suite only (MPM)")
    a = p.parse_args()
    first = a.run / "attempt_1"
    result = json.loads((first / "result.json").read_text())
    plan = json.loads((first / "plan.json").read_text())
    demo = json.loads((a.run / "demo.json").read_text())
    a.fixture.mkdir(parents=True, exist_ok=True)
    if (a.fixture / "observation").exists():
        shutil.rmtree(a.fixture / "observation")
    shutil.copytree(first / "observation", a.fixture / "observation")
    if a.transcript.resolve() != (a.fixture / "transcript.jsonl").resolve():
        shutil.copyfile(a.transcript, a.fixture / "transcript.jsonl")
    waypoints = [[*w["position"], *w["orientation"], w["gripper_width"]] for w in plan["waypoints"]]
    expected = {
        "world": a.world,
        "seed": a.seed,
        "k": a.k,
        "k_max": a.k_max,
        "attempts_max": a.attempts,
        **({"slow": True} if a.slow else {}),
        "first_plan": {"success": result["success"], "chosen_index": result["chosen_index"], "waypoints": waypoints},
        "demo": {k: demo[k] for k in ("success", "attempts", "judge_success", "vlm_calls", "rollouts", "verdict")},
    }
    (a.fixture / "expected.json").write_text(json.dumps(expected, indent=1) + "\n")
    print(
        f"wrote {a.fixture}: first plan success={result['success']}, demo success={demo['success']} "
        f"after {demo['attempts']} attempt(s), {demo['vlm_calls']} calls"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
