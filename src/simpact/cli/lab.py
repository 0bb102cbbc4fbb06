"""``simpact lab``: list the lab's task worlds, write an observation, execute a plan, run a reference solution."""

from __future__ import annotations

import click

from simpact.cli._common import Group, emit, handle_errors, json_option, seed_option


@click.group(cls=Group)
def lab() -> None:
    """Ground-truth task worlds: seeds 0-99 are for development, all others for evaluation."""


@lab.command("list")
@json_option
@handle_errors
def list_(as_json):
    """List the registered task worlds and their instructions."""
    from simpact.lab.registry import describe

    tasks = describe()  # from the registry's descriptors: no world is built
    emit({"tasks": tasks}, as_json, "\n".join(f"{n}: {i}" for n, i in tasks.items()))


_MOVE = click.option(
    "--move",
    default=None,
    metavar="X,Y,Z[,YAW_DEG]",
    help="See the world in a moved world frame (metres, degrees): camera, gripper, base, workspace "
    "and waypoints all move with it (default: the lab's own frame).",
)


@lab.command()
@click.argument("task")
@seed_option
@click.option("--out", "out_dir", type=click.Path(), required=True, help="Observation directory to write.")
@_MOVE
@json_option
@handle_errors
def observe(task, seed, out_dir, move, as_json):
    """Write TASK's observation (rgb.png, depth.npy, camera.json, instruction.txt, robot.json) to --out."""
    from simpact.lab.registry import make_world

    with make_world(task, seed, move=move) as w:
        obs = w.observe()
        obs.save(out_dir)
    emit(
        {"task": task, "seed": seed, "out": str(out_dir), "instruction": obs.instruction},
        as_json,
        f"wrote {out_dir}: {obs.instruction}",
    )


def _run(w, waypoints, out_dir):
    ex = w.execute(waypoints)
    if out_dir:
        ex.observation.save(out_dir)
    return ex


def _report(task, seed, ex, as_json, out_dir, extra=None):
    obj = {"task": task, "seed": seed, **ex.to_json(), **(extra or {})}
    if out_dir:
        obj["out"] = str(out_dir)
    emit(obj, as_json, f"{'SUCCESS' if ex.verdict.success else 'FAILURE'}: {ex.verdict.reason} ({ex.seconds:.1f} s)")


@lab.command()
@click.argument("task")
@seed_option
@click.option(
    "--plan",
    "plan_path",
    type=click.Path(exists=True),
    required=True,
    help='Plan file: action format or {"waypoints": [...]}.',
)
@click.option("--proposal", default=0, show_default=True, help="Which proposal of the plan file to run.")
@click.option(
    "--out", "out_dir", type=click.Path(), default=None, help="Write the final observation here (default: nowhere)."
)
@_MOVE
@json_option
@handle_errors
def execute(task, seed, plan_path, proposal, out_dir, move, as_json):
    """Execute PLAN (in the world frame, moved with --move) in TASK's ground-truth world and judge the result."""
    from simpact.actions.plan_file import load_plan, plan_waypoints
    from simpact.lab.registry import make_world

    with make_world(task, seed, move=move) as w:
        obs = w.observe()
        waypoints = plan_waypoints(load_plan(plan_path, proposal), obs.gripper, obs.workspace)
        ex = _run(w, waypoints, out_dir)
    _report(task, seed, ex, as_json, out_dir, {"waypoints": len(waypoints)})


@lab.command()
@click.argument("task")
@seed_option
@click.option("--naive", is_flag=True, help="Run the naive plan (which should fail) instead of the reference.")
@click.option(
    "--out", "out_dir", type=click.Path(), default=None, help="Write the final observation here (default: nowhere)."
)
@click.option(
    "--save-plan",
    type=click.Path(),
    default=None,
    help="Also write the plan as a waypoint file (default: not written).",
)
@json_option
@handle_errors
def solve(task, seed, naive, out_dir, save_plan, as_json):
    """Run TASK's scripted reference solution (from ground truth), or its naive plan."""
    import json
    from pathlib import Path

    from simpact import lab as lab_

    with lab_.make(task, seed) as w:
        waypoints = w.naive_plan() if naive else w.reference_solution()
        if save_plan:
            Path(save_plan).write_text(json.dumps({"waypoints": [p.to_context() for p in waypoints]}, indent=1))
        ex = _run(w, waypoints, out_dir)
    _report(task, seed, ex, as_json, out_dir, {"plan": "naive" if naive else "reference"})
