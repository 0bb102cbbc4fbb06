"""``simpact worlds``: list the registered worlds, install a benchmark's own environment, write an observation."""

from __future__ import annotations

import click

from simpact.cli._common import emit, handle_errors


@click.group()
def worlds() -> None:
    """Worlds simpact can plan for: the lab, the example, third-party benchmarks (Meta-World, ManiSkill)."""


@worlds.command("list")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
@handle_errors
def list_(as_json):
    """List the worlds, their tasks, and whether a benchmark's environment is installed."""
    from simpact.errors import SimpactError
    from simpact.worlds import registry
    from simpact.worlds.bridge import venvs

    out = {}
    for name in registry.names():
        try:
            entry = {"tasks": registry.tasks(name)}
        except SimpactError as exc:
            entry = {"tasks": [], "error": str(exc)}
        if name in venvs.ENVS:
            entry["installed"] = venvs.installed(name)
            entry["install"] = f"simpact worlds install {name}"
        out[name] = entry
    lines = [
        f"{n}: {', '.join(e['tasks']) or '?'}"
        + ("" if e.get("installed", True) else f"   (not installed: {e['install']})")
        for n, e in out.items()
    ]
    emit({"worlds": out}, as_json, "\n".join(lines))


@worlds.command()
@click.argument("name")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
@handle_errors
def install(name, as_json):
    """Create NAME's own virtual environment (under $SIMPACT_VENVS, default ~/.cache/simpact/venvs) and install
    the benchmark's pinned packages into it. Needs the package index, once."""
    from simpact.worlds.bridge import venvs

    spec = venvs.env(name)
    if not as_json:
        click.echo(f"installing {', '.join(spec.packages)} into {venvs.root() / spec.name} ...")
    exe = venvs.install(name)
    emit(
        {"name": name, "python": str(exe), "packages": list(spec.packages), "note": spec.note},
        as_json,
        f"installed {name}: {exe}" + (f"\nnote: {spec.note}" if spec.note else ""),
    )


@worlds.command()
@click.argument("spec")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--out", "out_dir", type=click.Path(), required=True, help="Observation directory to write.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
@handle_errors
def observe(spec, seed, out_dir, as_json):
    """Write the observation of world SPEC (NAME:TASK) at --seed to --out (docs/observation_format.md)."""
    from simpact.worlds import registry

    world = registry.make(spec, seed=seed)
    try:
        obs = world.observe()
        obs.save(out_dir)
    finally:
        world.close()
    emit(
        {"world": spec, "seed": seed, "out": str(out_dir), "instruction": obs.instruction},
        as_json,
        f"wrote {out_dir}: {obs.instruction}",
    )
