"""``simpact bench``: tasks x methods x seeds on a world, resumable, with the paper's tables as a report;
``simpact bench --recompute DIR`` rebuilds the tables from the run directories alone."""

from __future__ import annotations

import click

from simpact.cli._common import DEFAULT_SEED, Progress, emit, handle_errors, json_option


@click.command()
@click.option(
    "--world",
    default="lab",
    show_default=True,
    help="World kind (simpact worlds list): lab, example, metaworld, maniskill, ...; a benchmark world is built "
    "once per trial process and reset across seeds.",
)
@click.option(
    "--world-option",
    "world_option",
    multiple=True,
    metavar="KEY=VALUE",
    help="An option of the world's factory, repeatable (values parse as JSON, else text).",
)
@click.option(
    "--move",
    default=None,
    metavar="X,Y,Z[,YAW_DEG]",
    help="Every world seen in a moved world frame (default: its own frame).",
)
@click.option(
    "--tasks",
    default=None,
    help="Comma-separated task names, or 'all' (the tasks the world lists); no default: name them.",
)
@click.option(
    "--methods",
    default="simpact",
    show_default=True,
    help="Comma-separated planner variants (simpact, no_sampler, no_sim, no_optimizer, cem), with "
    "overrides as VARIANT:k=3[,k_max=6][,seed=N].",
)
@click.option(
    "--trials",
    type=int,
    default=None,
    help=f"Seeds {DEFAULT_SEED} .. {DEFAULT_SEED}+N-1 (the --seed default of every command) per task and method "
    "(default 10).",
)
@click.option(
    "--seeds",
    default=None,
    help="Seeds instead of --trials: N, A-B or a comma list (avoid 0-99, the lab's development seeds; "
    "default: 100 .. 100+trials-1).",
)
@click.option("--vlm", "vlm_spec", default="offline", show_default=True, help="VLM backend NAME[:MODEL].")
@click.option(
    "--vlm-option",
    "vlm_option",
    multiple=True,
    metavar="KEY=VALUE",
    help="A backend option, repeatable (e.g. transcript=PATH for replay, timeout_s=60); text values may name "
    "{world}, {task}, {method} and {seed}.",
)
@click.option(
    "--base-url",
    default=None,
    help="Server URL for OpenAI-compatible backends (vLLM, Ollama, ...; default: the provider's own).",
)
@click.option(
    "--out",
    "out_dir",
    type=click.Path(file_okay=False),
    default=None,
    help="Bench directory (results.jsonl, runs/, report/); rerunning the command resumes it. No default: "
    "name one (or --recompute DIR).",
)
@click.option("--workers", type=int, default=1, show_default=True, help="Trials at once.")
@click.option(
    "--rollout-workers", type=int, default=None, help="Rollout processes per trial (default: the cores left per trial)."
)
@click.option(
    "--executor",
    type=click.Choice(["local", "ray"]),
    default="local",
    show_default=True,
    help="local: this process or a process pool; ray: one Ray task per trial (RAY_ADDRESS, else local).",
)
@click.option(
    "--ray-storage",
    type=click.Choice(["copy", "shared"]),
    default="copy",
    show_default=True,
    help="copy: run directories travel to and from Ray workers; shared: --out is on every node.",
)
@click.option("--attempts", "max_attempts", type=int, default=3, show_default=True, help="Planning attempts per trial.")
@click.option("--concurrency", type=int, default=None, help="VLM calls in flight per trial (default 8).")
@click.option(
    "--max-calls", type=int, default=None, help="Stop a trial cleanly before its VLM call N + 1 (default: no limit)."
)
@click.option(
    "--max-cost-usd",
    type=float,
    default=None,
    help="Stop a trial cleanly before it costs more (USD; default: no limit).",
)
@click.option(
    "--record",
    is_flag=True,
    help="Record each trial's VLM exchanges in its run directory's transcript.jsonl, replayable with "
    "--vlm replay --vlm-option 'transcript=BENCH/runs/{world}/{task}/{method}/seed_{seed}/transcript.jsonl' "
    "(default: off).",
)
@click.option("--retry-errors", is_flag=True, help="Run again the trials recorded with an error.")
@click.option(
    "--recompute",
    "recompute_dir",
    type=click.Path(exists=True, file_okay=False),
    default=None,
    help="Rebuild results and report of this bench directory from its run directories; runs nothing "
    "(default: run the bench).",
)
@json_option
@handle_errors
def bench(
    world,
    world_option,
    move,
    tasks,
    methods,
    trials,
    seeds,
    vlm_spec,
    vlm_option,
    base_url,
    out_dir,
    workers,
    rollout_workers,
    executor,
    ray_storage,
    max_attempts,
    concurrency,
    max_calls,
    max_cost_usd,
    record,
    retry_errors,
    recompute_dir,
    as_json,
):
    """Run every task x method x seed trial (observe, perceive, plan, execute, judge, replan) and report."""
    from simpact.bench.harness import recompute, run_bench
    from simpact.bench.spec import BenchConfig, parse_methods, parse_seeds
    from simpact.cli._planning import parse_vlm_options
    from simpact.core.registry import did_you_mean
    from simpact.errors import ConfigError, RegistryError
    from simpact.worlds import registry

    if recompute_dir is not None:
        summary = recompute(recompute_dir)
        emit(summary, as_json, _human(summary))
        return
    if out_dir is None or tasks is None:
        raise ConfigError("name --tasks and --out (or --recompute DIR)")
    if trials is not None and seeds is not None:
        raise ConfigError("give --trials or --seeds, not both")
    if trials is not None and trials < 1:
        raise ConfigError(f"--trials must be at least 1, got {trials}")
    seed_list = parse_seeds(seeds) if seeds else tuple(range(DEFAULT_SEED, DEFAULT_SEED + (trials or 10)))
    task_list = registry.tasks(world) if tasks.strip() == "all" else [t.strip() for t in tasks.split(",") if t.strip()]
    if not task_list:
        raise ConfigError(f"world {world!r} lists no tasks: name them with --tasks")
    known = registry.tasks(world)  # an empty list: any task (the Franka takes an instruction)
    for t in task_list:
        if known and t not in known:
            raise RegistryError(f"unknown {world} task {t!r}{did_you_mean(t, known)}; tasks: {', '.join(known)}")
    planner = {
        k: v
        for k, v in (("concurrency", concurrency), ("max_calls", max_calls), ("max_cost_usd", max_cost_usd))
        if v is not None
    }
    if base_url:
        vlm_option = (*vlm_option, f"base_url={base_url}")
    try:
        config = BenchConfig(
            world=world,
            world_options=parse_vlm_options(world_option),
            move=move,
            tasks=tuple(task_list),
            methods=parse_methods(methods),
            seeds=seed_list,
            vlm=vlm_spec,
            vlm_options=parse_vlm_options(vlm_option),
            max_attempts=max_attempts,
            record=record,
            planner=planner,
            workers=workers,
            rollout_workers=rollout_workers,
            executor=executor,
            ray_storage=ray_storage,
            retry_errors=retry_errors,
        )
    except ValueError as exc:
        raise ConfigError(f"invalid bench options: {exc}") from exc
    with Progress(not as_json, keep=True) as say:
        summary = run_bench(config, out_dir, progress=say)
    emit(summary, as_json, _human(summary))


def _human(s: dict) -> str:
    lines = [f"{s['successes']}/{s['trials']} trials succeeded ({s['errors']} raised); report: {s['report']['html']}"]
    for task, by in s["by_task"].items():
        lines.append(f"  {task}: " + ", ".join(f"{m} {c['successes']}/{c['trials']}" for m, c in by.items()))
    return "\n".join(lines)
