"""``simpact perceive OBS_DIR --out SCENE_DIR [--vlm NAME] [--json]``: build a scene directory from an observation."""

from __future__ import annotations

import json

import click


@click.command("perceive")
@click.argument("obs_dir", type=click.Path(exists=True, file_okay=False))
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False), help="scene directory to write")
@click.option("--vlm", "vlm_name", default=None, help="VLM backend name (default: the offline answer table)")
@click.option("--json", "as_json", is_flag=True, help="print one JSON object")
def perceive_cmd(obs_dir: str, out_dir: str, vlm_name: str | None, as_json: bool) -> None:
    """Segment, reconstruct and parametrize the task objects of one RGB-D observation."""
    from simpact.core.observation import Observation
    from simpact.errors import SimpactError
    from simpact.perception.pipeline import perceive, write_scene_dir

    try:
        obs = Observation.load(obs_dir)
        vlm = None
        if vlm_name:
            from simpact.vlm import registry

            vlm = registry.get(vlm_name)
        perceived = perceive(obs, vlm=vlm)
        d = write_scene_dir(perceived, out_dir)
    except SimpactError as exc:
        if as_json:
            click.echo(json.dumps({"ok": False, "error": str(exc), "type": type(exc).__name__}))
            raise SystemExit(1) from exc
        raise click.ClickException(str(exc)) from exc
    if as_json:
        click.echo(json.dumps({"ok": True, "scene_dir": str(d), **perceived.summary()}))
        return
    for o in perceived.objects:
        click.echo(f"{o.name:20s} {o.kind:10s} {o.shape:10s} size={o.size_m} pos={o.position_m}")
    for w in perceived.warnings:
        click.echo(f"warning: {w}")
    click.echo(f"wrote {d} in {perceived.timings_s['total']:.2f} s")
