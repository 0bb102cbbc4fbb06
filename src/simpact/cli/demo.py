"""``simpact demo [TASK] [--world NAME:TASK] --seed N --out RUN_DIR``: the whole loop on a world (observe,
perceive, plan, execute, judge, replan if needed); the lab is the default world."""

from __future__ import annotations

import click

from simpact.cli._common import Progress, emit, handle_errors, json_option, seed_option
from simpact.cli._planning import (
    make_backend,
    make_config,
    parse_vlm_options,
    planner_options,
    vlm_options,
)


@click.command()
@click.argument("task", required=False)
@click.option(
    "--world",
    "world_spec",
    default=None,
    help="World NAME:TASK (e.g. lab:pivoting, example:push); default: the lab, with TASK.",
)
@click.option(
    "--move",
    default=None,
    metavar="X,Y,Z[,YAW_DEG]",
    help="Show the world in a moved world frame (metres, degrees): the frame test (default: its own frame).",
)
@click.option(
    "--world-option",
    "world_option",
    multiple=True,
    metavar="KEY=VALUE",
    help="An option of the world's factory, repeatable (values parse as JSON, else text), e.g. "
    "camera=corner3 for Meta-World, host=172.16.0.2 for the Franka.",
)
@click.option(
    "--dry-run/--no-dry-run",
    "dry_run",
    default=None,
    help="Worlds that move a real robot (franka): print the motions and a top-down picture instead of "
    "moving (default: a dry run the first time per robot host).",
)
@seed_option
@click.option("--out", "out_dir", type=click.Path(), required=True, help="Run directory.")
@click.option("--attempts", "max_attempts", type=int, default=3, show_default=True, help="Planning attempts at most.")
@click.option(
    "--identify/--no-identify",
    default=False,
    show_default=True,
    help="Before replanning, fit friction/mass (rope: friction/stiffness) to the executed attempt's outcome "
    "where it disagrees with its rollout (attempt_N/identification.json).",
)
@vlm_options
@planner_options
@json_option
@handle_errors
def demo(
    task,
    world_spec,
    world_option,
    dry_run,
    move,
    seed,
    out_dir,
    max_attempts,
    identify,
    vlm_spec,
    base_url,
    vlm_option,
    record,
    reuse,
    variant,
    k,
    k_max,
    workers,
    concurrency,
    max_calls,
    max_cost_usd,
    as_json,
):
    """Run the full loop on a world's TASK and print whether it succeeded."""
    from simpact.errors import ConfigError
    from simpact.planning.replan import ReplanConfig, demo_summary, plan_and_execute
    from simpact.planning.report import record_invocation, resumed_sentence, run_call_totals
    from simpact.planning.rundir import RunDir
    from simpact.worlds import registry
    from simpact.worlds.moved import MovedFrame, parse_move

    if (task is None) == (world_spec is None):
        raise ConfigError("name the task once: `simpact demo TASK` (a lab task) or `simpact demo --world NAME:TASK`")
    spec = world_spec or task
    planner = make_config(variant, k, k_max, workers, concurrency, max_calls, max_cost_usd)
    config = ReplanConfig(max_attempts=max_attempts, planner=planner, identify=identify)
    backend = make_backend(vlm_spec, base_url, vlm_option, record, reuse)
    world_options = parse_vlm_options(world_option)  # the same KEY=VALUE syntax
    if dry_run is not None:
        world_options["dry_run"] = dry_run
    world = registry.make(spec, seed=seed, **world_options)
    if move:
        world = MovedFrame(world, parse_move(move))
    try:
        with Progress(not as_json) as say:
            result = plan_and_execute(world, backend, config, run_dir=out_dir, progress=say)
    finally:
        world.close()
    name, task = registry.parse_spec(spec)
    summary = {"world": name, "task": task, "seed": seed, "move": move, **demo_summary(result), "run_dir": out_dir}
    RunDir(out_dir).write_json("demo.json", summary)
    record_invocation(out_dir, "demo", summary)
    totals = run_call_totals(out_dir)
    summary["run_vlm"] = totals.to_json()  # every call of the run directory, earlier invocations included
    human = (
        f"{task} seed {seed}: {'SUCCESS' if summary['success'] else 'failure'} after {summary['attempts']} "
        f"attempt(s); {resumed_sentence(summary, totals)}; "
        f"{summary['rollouts']} rollouts, {summary['seconds']['total']:.1f} s; see `simpact report {out_dir}`"
        + (f"\n{summary['stopped']}" if summary["stopped"] else "")
    )
    emit(summary, as_json, human)
