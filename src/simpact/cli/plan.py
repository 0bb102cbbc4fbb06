"""``simpact plan OBS_DIR --out RUN_DIR``: plan from a saved observation and write the run directory."""

from __future__ import annotations

import click

from simpact.cli._common import Progress, emit, handle_errors, json_option
from simpact.cli._planning import make_backend, make_config, planner_options, vlm_options


@click.command()
@click.argument("obs_dir", type=click.Path(exists=True, file_okay=False))
@click.option("--out", "out_dir", type=click.Path(), required=True, help="Run directory (resumed if it exists).")
@click.option(
    "--scene",
    "scene_path",
    type=click.Path(exists=True),
    default=None,
    help="Use this scene.json instead of perceiving one (default: perceive the observation).",
)
@vlm_options
@planner_options
@json_option
@handle_errors
def plan(
    obs_dir,
    out_dir,
    scene_path,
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
    """Plan an action sequence for the observation in OBS_DIR (Algorithm 1 or an ablation)."""
    from simpact.core.observation import Observation
    from simpact.core.scene import SceneSpec
    from simpact.planning import plan as run_plan
    from simpact.planning.report import record_invocation, resumed_sentence, run_call_totals

    observation = Observation.load(obs_dir)
    config = make_config(variant, k, k_max, workers, concurrency, max_calls, max_cost_usd)
    backend = make_backend(vlm_spec, base_url, vlm_option, record, reuse)
    scene = SceneSpec.load(scene_path) if scene_path else None
    with Progress(not as_json) as say:
        result = run_plan(observation, vlm=backend, config=config, scene=scene, run_dir=out_dir, progress=say)
    record_invocation(out_dir, "plan", result.summary())
    totals = run_call_totals(out_dir)
    summary = {
        **result.summary(),
        "run_dir": out_dir,
        "run_vlm": totals.to_json(),  # every call of the run directory, earlier invocations included
        "waypoints": [w.to_context() for w in result.waypoints],
    }
    human = (
        f"{'success' if result.success else 'no success'} ({result.reason}); chosen #{result.chosen_index}; "
        f"{resumed_sentence(result.summary(), totals)}; {result.rollouts} rollouts"
        + (f" ({result.resumed_rollouts} reused)" if result.resumed_rollouts else "")
        + f", {result.seconds['total']:.1f} s; "
        f"run directory {out_dir} (simpact report {out_dir})" + (f"\n{result.stopped}" if result.stopped else "")
    )
    emit(summary, as_json, human)
