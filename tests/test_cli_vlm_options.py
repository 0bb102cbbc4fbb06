"""Backend options reach the backend from the command line, a bad one is refused with its name, and --record
writes a transcript that the replay backend answers from."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from simpact.cli._planning import make_backend, parse_vlm_options
from simpact.cli.main import main
from simpact.errors import ConfigError
from simpact.vlm.backends.replay import RecordingBackend, ReplayBackend
from simpact.vlm.protocol import VLMRequest


def test_values_parse_as_json_and_otherwise_stay_text():
    assert parse_vlm_options(["timeout_s=60", "temperature=0.5", "directory=runs/q", "structured=false"]) == {
        "timeout_s": 60,
        "temperature": 0.5,
        "directory": "runs/q",
        "structured": False,
    }
    with pytest.raises(ConfigError, match="KEY=VALUE"):
        parse_vlm_options(["timeout_s"])


def test_options_reach_the_backend_and_an_unknown_one_names_itself(tmp_path):
    b = make_backend("manual", None, [f"directory={tmp_path}", "timeout_s=5"])
    assert b.options.timeout_s == 5 and str(b.options.directory) == str(tmp_path)
    with pytest.raises(ConfigError, match="bogus"):
        make_backend("manual", None, ["bogus=1"])


def test_the_command_line_refuses_an_unknown_option_before_running(tmp_path):
    r = CliRunner().invoke(
        main,
        [
            "demo",
            "--world",
            "example:push",
            "--out",
            str(tmp_path / "run"),
            "--vlm",
            "manual",
            "--vlm-option",
            "bogus=1",
            "--json",
        ],
    )
    assert r.exit_code == 2
    assert "bogus" in json.loads(r.output)["message"]
    assert not (tmp_path / "run").exists()


def test_a_recorded_exchange_replays(tmp_path):
    path = tmp_path / "t.jsonl"
    b = make_backend("scripted", None, ['replies=["{\\"success\\": true}"]'], record=str(path))
    assert isinstance(b, RecordingBackend)
    req = VLMRequest(role="judge", system="s", text="did it work?")
    first = b.complete(req)
    again = ReplayBackend(path).complete(req)
    assert again.text == first.text and path.read_text().count("\n") == 1


def test_a_world_option_the_world_does_not_take_is_refused_by_name(tmp_path):
    r = CliRunner().invoke(
        main,
        ["demo", "--world", "example:push", "--out", str(tmp_path / "run"), "--world-option", "colour=blue", "--json"],
    )
    assert r.exit_code == 2 and "colour" in json.loads(r.output)["message"]
    r = CliRunner().invoke(
        main, ["demo", "--world", "example:push", "--out", str(tmp_path / "run"), "--dry-run", "--json"]
    )
    assert r.exit_code == 2 and "dry_run" in json.loads(r.output)["message"]
