"""``simpact demo TASK --seed N --out RUN_DIR``: the whole loop on a lab world (observe, perceive, plan, execute,
judge, replan if needed)."""

from __future__ import annotations

import click

from simpact.cli._common import emit, handle_errors
from simpact.cli._planning import Progress, make_backend, make_config, planner_options, vlm_options


@click.command()
@click.argument("task")
@click.option("--seed", type=int, default=100, show_default=True, help="Lab seed (0-99 development, others evaluation).")
@click.option("--out", "out_dir", type=click.Path(), required=True, help="Run directory.")
@click.option("--attempts", "max_attempts", type=int, default=3, show_default=True, help="Planning attempts at most.")
@vlm_options
@planner_options
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
@handle_errors
def demo(task, seed, out_dir, max_attempts, vlm_spec, base_url, variant, k, k_max, workers, as_json):
    """Run the full loop on the lab world TASK and print whether it succeeded."""
    from simpact.lab import make
    from simpact.planning.replan import ReplanConfig, demo_summary, plan_and_execute
    from simpact.planning.rundir import RunDir

    config = ReplanConfig(max_attempts=max_attempts, planner=make_config(variant, k, k_max, workers))
    backend = make_backend(vlm_spec, base_url)
    with make(task, seed=seed) as world, Progress(not as_json) as say:
        result = plan_and_execute(world, backend, config, run_dir=out_dir, progress=say)
    summary = {"task": task, "seed": seed, **demo_summary(result), "run_dir": out_dir}
    RunDir(out_dir).write_json("demo.json", summary)
    human = (f"{task} seed {seed}: {'SUCCESS' if summary['success'] else 'failure'} after {summary['attempts']} "
             f"attempt(s); {summary['vlm_calls']} VLM calls, {summary['rollouts']} rollouts, "
             f"{summary['seconds']['total']:.1f} s; see `simpact report {out_dir}`")
    emit(summary, as_json, human)
