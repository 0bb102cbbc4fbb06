"""One command line: every failure in one JSON shape under --json (usage errors included), every option documented
with its default, one --seed, the VLM options wherever a VLM is called, suggestions for mistyped names, an empty
instruction that names its file, every world's status, and a report that refuses what is not a run."""

from __future__ import annotations

import json
import shutil
from collections.abc import Iterator
from pathlib import Path

import click
import pytest
from click.testing import CliRunner

from simpact.cli._common import DEFAULT_SEED, Progress
from simpact.cli.main import main

ROOT = Path(__file__).resolve().parents[1]


def _invoke(args: list[str]) -> tuple[int, str]:
    r = CliRunner().invoke(main, args)
    return r.exit_code, r.stdout


def _error(args: list[str]) -> dict:
    code, out = _invoke(args)
    lines = [ln for ln in out.splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1, out
    obj = json.loads(lines[0])
    assert set(obj) == {"ok", "error", "message"} and obj["ok"] is False, obj
    return obj


def _commands(cmd: click.Command = main, path: tuple[str, ...] = ("simpact",)) -> Iterator[tuple[str, click.Command]]:
    if isinstance(cmd, click.Group):
        ctx = click.Context(cmd)
        for name in cmd.list_commands(ctx):
            sub = cmd.get_command(ctx, name)
            assert sub is not None
            yield from _commands(sub, (*path, name))
    else:
        yield " ".join(path), cmd


def _options(cmd: click.Command) -> dict[str, click.Option]:
    return {o.opts[0]: o for o in cmd.params if isinstance(o, click.Option) and o.name != "help"}


@pytest.fixture(scope="module")
def obs_dir(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("obs") / "obs"
    code, out = _invoke(["lab", "observe", "non_toppling_push", "--seed", "3", "--out", str(d), "--json"])
    assert code == 0, out
    return d


@pytest.mark.parametrize(
    "args, kind",
    [
        (["plan", "--json"], "MissingParameter"),
        (["plan", "nowhere", "--out", "x", "--json"], "BadParameter"),
        (["lab", "observe", "pivoting", "--bogus", "--json"], "NoSuchOption"),
        (["lab", "observe", "pivoting", "--seed", "three", "--out", "x", "--json"], "BadParameter"),
        (["pln", "--json"], "UsageError"),
        (["worlds", "lst", "--json"], "UsageError"),
    ],
)
def test_a_usage_error_under_json_prints_the_one_error_object(args, kind):
    """A missing argument, an unknown option, a bad value or an unknown command exits 2 with {ok, error, message}."""
    err = _error(args)
    assert err["error"] == kind and "--help" in err["message"]


def test_an_unknown_command_is_answered_with_the_closest_one():
    """`simpact pln` suggests plan; `simpact lab obsrve` suggests observe."""
    assert "did you mean 'plan'" in _error(["pln", "--json"])["message"]
    assert "did you mean 'observe'" in _error(["lab", "obsrve", "--json"])["message"]


def test_perceive_and_plan_report_a_bad_observation_in_the_same_shape(tmp_path):
    """Both commands turn a broken observation directory into the same error object and exit code."""
    (tmp_path / "obs").mkdir()
    a = _error(["perceive", str(tmp_path / "obs"), "--out", str(tmp_path / "s"), "--json"])
    b = _error(["plan", str(tmp_path / "obs"), "--out", str(tmp_path / "r"), "--json"])
    assert a["error"] == b["error"] == "ObservationError" and a["message"] == b["message"]


def test_every_option_is_documented_with_its_default():
    """Each option has help text, and one that is not a flag, repeatable or required states its default."""
    bad = []
    for path, cmd in _commands():
        for name, o in _options(cmd).items():
            if not o.help:
                bad.append(f"{path} {name}: no help")
            elif not (o.is_flag or o.multiple or o.required or o.show_default or "default" in o.help.lower()):
                bad.append(f"{path} {name}: default {o.default!r} not stated")
    assert not bad, "\n".join(bad)


def test_seed_means_the_same_and_defaults_to_an_evaluation_seed_everywhere():
    """Every --seed has one help text and the default 100 (lab seeds 0-99 are for development)."""
    seeds = {path: _options(cmd)["--seed"] for path, cmd in _commands() if "--seed" in _options(cmd)}
    assert {"simpact demo", "simpact lab observe", "simpact lab solve", "simpact lab execute"} <= set(seeds)
    assert "simpact worlds observe" in seeds
    assert {o.default for o in seeds.values()} == {DEFAULT_SEED} == {100}
    assert len({o.help for o in seeds.values()}) == 1 and "0-99" in str(next(iter(seeds.values())).help)


def test_every_command_that_calls_a_vlm_takes_the_vlm_options_with_one_wording():
    """plan, demo and perceive take --vlm, --vlm-option, --base-url, --record and --reuse, worded as plan's;
    bench takes --vlm, --vlm-option and --base-url."""
    cmds = dict(_commands())
    want = ["--vlm", "--vlm-option", "--base-url", "--record", "--reuse"]
    plan = _options(cmds["simpact plan"])
    for path in ("simpact demo", "simpact perceive"):
        opts = _options(cmds[path])
        assert all(o in opts for o in want), path
        assert [opts[o].help for o in want] == [plan[o].help for o in want], path
    assert {"--vlm", "--vlm-option", "--base-url"} <= set(_options(cmds["simpact bench"]))


def test_perceive_hands_its_vlm_options_to_the_backend(obs_dir, tmp_path):
    """`perceive --vlm manual --vlm-option ...` reaches the manual backend: an option it lacks is named."""
    err = _error(
        ["perceive", str(obs_dir), "--out", str(tmp_path / "s"), "--vlm", "manual", "--vlm-option", "bogus=1", "--json"]
    )
    assert "bogus" in err["message"]


def test_an_empty_instruction_names_instruction_txt_and_the_fix(obs_dir, tmp_path):
    """perceive and plan both exit 2 and say which file is empty and what to write in it."""
    empty = tmp_path / "empty"
    shutil.copytree(obs_dir, empty)
    (empty / "instruction.txt").write_text("\n")
    for args in (
        ["perceive", str(empty), "--out", str(tmp_path / "s")],
        ["plan", str(empty), "--out", str(tmp_path / "r")],
    ):
        msg = _error([*args, "--json"])["message"]
        assert str(empty / "instruction.txt") in msg and "write the task's instruction" in msg


@pytest.mark.parametrize(
    "args, suggestion",
    [
        (["demo", "bowl_stackin", "--out", "{tmp}/r"], "bowl_stacking"),
        (["demo", "--world", "lb:push", "--out", "{tmp}/r"], "lab"),
        (["lab", "observe", "pivotin", "--out", "{tmp}/o"], "pivoting"),
        (["plan", "{obs}", "--out", "{tmp}/r", "--vlm", "ofline"], "offline"),
        (["bench", "--tasks", "pivotin", "--out", "{tmp}/b"], "pivoting"),
        (["plan", "{obs}", "--out", "{tmp}/r", "--planner", "simpakt"], "simpact"),
    ],
)
def test_a_mistyped_task_world_backend_or_planner_gets_the_closest_name(args, suggestion, obs_dir, tmp_path):
    """Each unknown name is refused before anything runs, with "did you mean" and the valid names."""
    args = [a.format(tmp=tmp_path, obs=obs_dir) for a in args]
    err = _error([*args, "--json"])
    assert f"did you mean '{suggestion}'" in err["message"]
    assert not any(tmp_path.iterdir())


def test_worlds_list_gives_every_world_a_status():
    """Each world is ready, installed, not installed or unavailable, and none is listed with a bare '?'."""
    code, out = _invoke(["worlds", "list", "--json"])
    worlds = json.loads(out)["worlds"]
    assert code == 0 and {"lab", "example", "franka"} <= set(worlds)
    assert all(w["status"] in {"ready", "installed", "not installed", "unavailable"} for w in worlds.values())
    assert worlds["lab"]["status"] == "ready" and worlds["example"]["status"] == "ready"
    code, human = _invoke(["worlds", "list"])
    assert code == 0 and "?" not in human and "any instruction (franka:INSTRUCTION)" in human


def test_report_refuses_a_directory_that_is_not_a_run(obs_dir, tmp_path):
    """An observation directory is refused with what to do, and no page is written into it."""
    err = _error(["report", str(obs_dir), "--json"])
    assert "not a run directory" in err["message"] and "simpact plan" in err["message"]
    assert not (obs_dir / "report.html").exists()
    assert "not a run directory" in _error(["report", str(tmp_path), "--json"])["message"]


def test_progress_goes_to_stderr_and_stays_silent_under_json(capsys):
    """Long work shows its progress lines on stderr; disabled (--json) it writes nothing at all."""
    with Progress(True, keep=True) as say:
        say("trial 1 of 2: success")
    assert "trial 1 of 2: success" in capsys.readouterr().err
    with Progress(False, keep=True) as say:
        say("trial 1 of 2: success")
    captured = capsys.readouterr()
    assert captured.err == "" and captured.out == ""
