"""``simpact perceive OBS_DIR --out SCENE_DIR [--vlm NAME[:MODEL]] [--json]``: build a scene directory from an
observation."""

from __future__ import annotations

import click

from simpact.cli._common import emit, handle_errors, json_option
from simpact.cli._planning import make_backend, vlm_options


@click.command("perceive")
@click.argument("obs_dir", type=click.Path(exists=True, file_okay=False))
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False), help="Scene directory to write.")
@vlm_options
@json_option
@handle_errors
def perceive_cmd(obs_dir, out_dir, vlm_spec, base_url, vlm_option, record, reuse, as_json) -> None:
    """Segment, reconstruct and parametrize the task objects of one RGB-D observation."""
    from simpact.core.observation import Observation
    from simpact.perception.pipeline import perceive, write_scene_dir

    obs = Observation.load(obs_dir)
    # The offline stand-in's answers come from perception's own table, with no call made.
    plain = vlm_spec == "offline" and not (record or reuse or vlm_option)
    vlm = None if plain else make_backend(vlm_spec, base_url, vlm_option, record, reuse)
    perceived = perceive(obs, vlm=vlm)
    d = write_scene_dir(perceived, out_dir)
    lines = [f"{o.name:20s} {o.kind:10s} {o.shape:10s} size={o.size_m} pos={o.position_m}" for o in perceived.objects]
    lines += [f"warning: {w}" for w in perceived.warnings]
    lines.append(f"wrote {d} in {perceived.timings_s['total']:.2f} s")
    emit({"ok": True, "scene_dir": str(d), **perceived.summary()}, as_json, "\n".join(lines))
