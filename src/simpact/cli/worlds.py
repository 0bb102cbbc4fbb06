"""``simpact worlds``: list the registered worlds, install a benchmark's own environment, write an observation."""

from __future__ import annotations

import click

from simpact.cli._common import Group, Progress, emit, handle_errors, json_option, seed_option


@click.group(cls=Group)
def worlds() -> None:
    """Worlds simpact can plan for: the lab, the example, third-party benchmarks (Meta-World, ManiSkill)."""


@worlds.command("list")
@json_option
@handle_errors
def list_(as_json):
    """List every world with its status (ready, installed, not installed, unavailable) and its tasks."""
    from simpact.worlds import registry

    out = {name: _describe(name) for name in registry.names()}
    width = max((len(n) for n in out), default=0)
    lines = []
    for n, e in out.items():
        tasks = ", ".join(e["tasks"]) or f"any instruction ({n}:INSTRUCTION)"
        fix = f"   ({e['fix']})" if e.get("fix") else ""
        lines.append(f"{n:<{width}}  {e['status']:<13}  {tasks}{fix}")
    emit({"worlds": out}, as_json, "\n".join(lines))


def _describe(name: str) -> dict:
    """A world's status and tasks. A benchmark is installed or not (its own venv); any other world is ready when
    its module imports, else unavailable with the fix."""
    from simpact.errors import SimpactError
    from simpact.worlds import registry
    from simpact.worlds.bridge import venvs

    try:
        entry: dict = {"tasks": registry.tasks(name), "status": "ready"}
    except SimpactError as exc:
        entry = {"tasks": [], "status": "unavailable", "error": str(exc), "fix": str(exc)}
    if name in venvs.ENVS:
        entry["installed"] = venvs.installed(name)
        entry["install"] = f"simpact worlds install {name}"
        if entry["status"] == "ready":
            entry["status"] = "installed" if entry["installed"] else "not installed"
            if not entry["installed"]:
                entry["fix"] = entry["install"]
    return entry


@worlds.command()
@click.argument("name")
@json_option
@handle_errors
def install(name, as_json):
    """Create NAME's own virtual environment (under $SIMPACT_VENVS, default ~/.cache/simpact/venvs) and install
    the benchmark's pinned packages into it. Needs the package index, once."""
    from simpact.worlds.bridge import venvs

    spec = venvs.env(name)
    with Progress(not as_json) as say:
        say(f"installing {', '.join(spec.packages)} into {venvs.root() / spec.name} (pip, minutes)")
        exe = venvs.install(name)
    emit(
        {"name": name, "python": str(exe), "packages": list(spec.packages), "note": spec.note},
        as_json,
        f"installed {name}: {exe}" + (f"\nnote: {spec.note}" if spec.note else ""),
    )


@worlds.command()
@click.argument("spec")
@seed_option
@click.option("--out", "out_dir", type=click.Path(), required=True, help="Observation directory to write.")
@json_option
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
