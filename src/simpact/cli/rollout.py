"""``simpact rollout SCENE PLAN --out DIR``: run a plan on a scene and write the rollout directory."""

from __future__ import annotations

import time

import click

from simpact.cli._common import Progress, emit, handle_errors, json_option


@click.command()
@click.argument("scene", type=click.Path(exists=True))
@click.argument("plan", type=click.Path(exists=True))
@click.option("--out", "out_dir", type=click.Path(), required=True, help="Rollout directory to write.")
@click.option("--proposal", default=0, show_default=True, help="Which proposal of the plan file to run.")
@click.option("--camera", default=None, help="Scene camera for screenshots (default: the first).")
@click.option(
    "--animation", type=click.Choice(["gif", "mp4"]), default=None, help="Also write an animation (default: none)."
)
@click.option("--no-screenshots", is_flag=True, help="Skip screenshots (faster).")
@json_option
@handle_errors
def rollout(scene, plan, out_dir, proposal, camera, animation, no_screenshots, as_json):
    """Roll PLAN (either action format, or waypoints) out on SCENE (scene.json or a scene directory)."""
    import numpy as np

    from simpact.actions.plan_file import load_plan, plan_waypoints
    from simpact.core.geometry import tilt_angle
    from simpact.core.scene import SceneSpec
    from simpact.core.types import GripperState
    from simpact.sim.context import write_rollout_dir
    from simpact.sim.factory import make_simulator
    from simpact.sim.protocol import RecordOptions

    t0 = time.perf_counter()
    spec = SceneSpec.load(scene)
    start = GripperState(pose=spec.gripper.start, width_m=spec.gripper.start_width_m)
    waypoints = plan_waypoints(load_plan(plan, proposal), start, spec.workspace)
    record = RecordOptions(screenshots=not no_screenshots, camera=camera, frames_every_s=0.1 if animation else None)
    with Progress(not as_json) as say:
        say(f"rolling out {len(waypoints)} waypoints")
        sim = make_simulator(spec)
        try:
            result = sim.rollout(sim.initial_state(), waypoints, record)
        finally:
            sim.close()
    write_rollout_dir(result, out_dir, spec.object_names, animation=animation)
    objects = {}
    for name, o in result.final.objects.items():
        d = {"position": [round(float(v), 4) for v in o.position_m]}
        if o.kind == "rigid":
            d["orientation"] = [round(float(v), 4) for v in o.quat_wxyz]
            d["tilt_deg"] = round(float(np.degrees(tilt_angle(o.quat_wxyz))), 2)
            d["displacement_m"] = [
                round(float(a - b), 4) for a, b in zip(o.position_m, result.initial.objects[name].position_m)
            ]
        objects[name] = d
    summary = {
        "ok": result.ok,
        "failure": result.failure,
        "snapshots": len(result.snapshots),
        "objects": objects,
        "seconds": round(time.perf_counter() - t0, 3),
        "rollout_seconds": round(result.wall_time_s, 3),
        "solver": result.solver,
        "out": str(out_dir),
    }
    human = f"{'ok' if result.ok else 'FAILED: ' + str(result.failure)}; {len(result.snapshots)} snapshots in {out_dir}"
    for n, d in objects.items():
        human += f"\n  {n}: position {d['position']}" + (f", tilt {d['tilt_deg']} deg" if "tilt_deg" in d else "")
    emit(summary, as_json, human)
