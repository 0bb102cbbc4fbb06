"""Deformable simulators in one run: the projective-dynamics rope (speed, a shape_rope rollout, agreement with
the lab's MuJoCo flex rope on the same grasp-and-pull) and the Warp MPM solver (substeps/s, particle
updates/s, shape_dough and sweeping rollouts, Warp against the same MPM in plain numpy).

    python benchmarks/deformables.py

Prints the tables, then, as its last line, one JSON object with all the figures.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from deformables_mpm import run_mpm_benchmarks  # noqa: E402
from deformables_rope import run_rope_benchmarks  # noqa: E402

from simpact.bench import print_figures, print_table  # noqa: E402


def main() -> None:
    rope = run_rope_benchmarks()
    print_table(
        ["figure", "value"],
        [[k, v] for k, v in rope.items()],
        title="Rope: planner projective dynamics vs MuJoCo flex rope",
    )
    print()
    mpm = run_mpm_benchmarks()  # prints its own table
    figures = {**rope, **mpm}
    print_figures({k: (round(v, 5) if isinstance(v, float) else v) for k, v in figures.items()})


if __name__ == "__main__":
    main()
