"""Sim-versus-world agreement, as the paper measures it.

For each lab task and evaluation seed, every plan the planner simulated in a planning run (the K sampled ones and
the optimized ones: the rollouts of the run directory) is executed in a fresh lab world built from the same seed,
and the lab's own success condition on the rollout's final simulated state (not the VLM judge) is compared with
the lab's verdict after execution (``simpact.bench.agreement``). Also measured: the mean final-position error of
the task's rigid objects between rollout and world, and for deformables a shape error (rope: mean distance of
arc-length-matched centreline points; dough: mean difference of the footprint's sides; beans: symmetric Chamfer
distance), both in the world frame.

    python benchmarks/sim_real_agreement.py [--tasks non_toppling_push,...] [--seeds 100-104] \
        [--from-runs BENCH_DIR [--method simpact]] [--out DIR] [--jsonl FILE]

``--from-runs`` reads the run directories a ``simpact bench`` wrote (``BENCH_DIR/runs/lab/<task>/<method>/seed_<n>/
attempt_1``, the plan made from the world's initial observation) and writes nothing there; a run not finished
yet is reported as missing. Without it each task and seed is planned as ``simpact demo`` plans it (offline
backend, default planner configuration, the first attempt) into ``--out`` in the same layout (reused when run
again). Seeds 0-99 are for development; the default 100-104 are evaluation seeds, nothing is tuned on them.

Prints one row per plan and its disagreements, the confusion table per task and overall, then one JSON object of
figures as the last line.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

ALL_TASKS = (
    "non_toppling_push",
    "bowl_stacking",
    "pivoting",
    "avoid_obstacle",
    "shape_rope",
    "shape_dough",
    "sweeping",
)


def _cm(v) -> str:
    return "-" if v is None else f"{100 * v:.1f}"


def _show(c) -> None:
    """One plan's row, and both reasons where sim and world disagree."""
    flag = "" if c.sim_success == c.world_success else "  <- disagree"
    print(
        f"{c.task:18s} {c.seed:4d} {c.rollout_dir:14s} {c.stage:9s} {'*' if c.chosen else ' '} "
        f"sim {str(c.sim_success):5s} world {str(c.world_success):5s} rigid {_cm(c.rigid_error_m):>5s} "
        f"(worst {_cm(c.rigid_error_max_m):>5s}) cm "
        f"shape {_cm(c.shape_error_m):>5s} cm {c.world_seconds:5.1f} s{flag}",
        flush=True,
    )
    if flag:
        print(f"{'':24s}sim: {c.sim_reason}\n{'':24s}world: {c.world_reason}", flush=True)


def main() -> None:
    from simpact.bench import parse_seeds, print_figures, print_table
    from simpact.bench.agreement import (
        SUMMARY_HEADERS,
        bench_attempt_dir,
        check_run,
        figures,
        plan_run,
        summary_rows,
    )
    from simpact.planning.rundir import is_planned

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tasks", default=",".join(ALL_TASKS), help="comma list of lab tasks")
    ap.add_argument("--seeds", default="100-104", help="N, A-B or a comma list (simpact.bench.parse_seeds)")
    ap.add_argument("--from-runs", dest="from_runs", default=None, help="a bench directory to read plans from")
    ap.add_argument("--method", default="simpact", help="the bench method (planner variant) whose runs to read")
    ap.add_argument("--out", default=None, help="where to plan without --from-runs (default: a temporary folder)")
    ap.add_argument("--jsonl", default=None, help="also write one JSON line per plan here")
    a = ap.parse_args()
    tasks = [t.strip() for t in a.tasks.split(",") if t.strip()]
    seeds = parse_seeds(a.seeds)
    t_all = time.perf_counter()
    tmp = None
    if a.from_runs is None and a.out is None:
        tmp = tempfile.TemporaryDirectory(prefix="sim_real_agreement_")
    root = Path(a.from_runs or a.out or tmp.name)  # type: ignore[union-attr]

    checks, missing, plan_seconds = [], [], 0.0
    for task in tasks:
        for seed in seeds:
            attempt = bench_attempt_dir(root, task, seed, a.method)
            if a.from_runs is None:
                t = time.perf_counter()
                plan_run(task, seed, root, a.method)
                plan_seconds += time.perf_counter() - t
            if not is_planned(attempt):
                missing.append(f"{task}:{seed}")
                print(f"{task} seed {seed}: no finished planning run at {attempt}", flush=True)
                continue
            checks += check_run(task, seed, attempt, progress=_show)
    if a.jsonl:
        Path(a.jsonl).write_text("".join(json.dumps(c.to_json()) + "\n" for c in checks))
    print_table(
        SUMMARY_HEADERS,
        summary_rows(checks, tasks),
        title="Sim versus world, every simulated plan (the lab's condition on both; '*' above: the plan the run chose)",
    )
    figs = figures(checks, tasks)
    figs.update(
        {
            "seeds": a.seeds,
            "source": "bench runs" if a.from_runs else "planned here",
            "method": a.method,
            "missing_runs": missing,
            "planning_s": round(plan_seconds, 1),
            "wall_s": round(time.perf_counter() - t_all, 1),
        }
    )
    if tmp is not None:
        tmp.cleanup()
    print_figures(figs)


if __name__ == "__main__":
    main()
