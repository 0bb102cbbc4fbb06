"""Lab execution: each task's reference solution and naive plan over seeds, with success and execution time.

    python benchmarks/lab_execution.py [--seeds 100-109] [TASK ...]

The acceptance bar of the lab: the reference succeeds on at least 9 of 10 evaluation seeds per task, the
naive plan fails, and executing one plan takes under 10 s on a 2-core machine.
"""

from __future__ import annotations

import argparse
import time

from simpact import lab
from simpact.bench import print_figures, print_table


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("tasks", nargs="*")
    ap.add_argument("--seeds", default="100-109")
    a = ap.parse_args()
    lo, hi = (int(v) for v in a.seeds.split("-"))
    tasks = a.tasks or lab.names()
    rows, figures = [], {}
    for task in tasks:
        ref_ok = naive_ok = 0
        times = []
        for seed in range(lo, hi + 1):
            with lab.make(task, seed=seed) as w:
                ex = w.execute(w.reference_solution())
            times.append(ex.seconds)
            ref_ok += ex.verdict.success
            with lab.make(task, seed=seed) as w:
                naive_ok += w.execute(w.naive_plan()).verdict.success
        n = hi - lo + 1
        rows.append([task, f"{ref_ok}/{n}", f"{naive_ok}/{n}", sum(times) / n, max(times)])
        figures[task] = {
            "reference_successes": ref_ok,
            "naive_successes": naive_ok,
            "runs": n,
            "mean_execution_s": round(sum(times) / n, 3),
            "max_execution_s": round(max(times), 3),
        }
    print_table(
        ["task", "reference ok", "naive ok", "mean s/plan", "max s/plan"],
        rows,
        title=f"lab reference and naive plans, seeds {lo}-{hi} ({time.strftime('%Y-%m-%d %H:%M')})",
    )
    print_figures(figures)


if __name__ == "__main__":
    main()
