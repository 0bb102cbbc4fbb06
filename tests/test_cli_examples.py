"""The documented commands work: the README's rollout examples, --help, and --json output."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from simpact.cli.main import main

ROOT = Path(__file__).resolve().parents[1]


def _run(args):
    res = CliRunner().invoke(main, args, catch_exceptions=False)
    return res.exit_code, res.output


@pytest.mark.parametrize("plan, toppled", [("push_high.json", True), ("push_low.json", False)])
def test_readme_rollout_examples_topple_or_slide_the_carton(tmp_path, plan, toppled):
    """push_high topples the carton (> 60 deg); push_low keeps it upright (< 10 deg) and moves it >= 5 cm."""
    code, out = _run(
        [
            "rollout",
            str(ROOT / "examples/scenes/carton.json"),
            str(ROOT / "examples/plans" / plan),
            "--out",
            str(tmp_path),
            "--json",
        ]
    )
    assert code == 0
    summary = json.loads(out)
    carton = summary["objects"]["white_carton"]
    if toppled:
        assert carton["tilt_deg"] > 60
    else:
        assert carton["tilt_deg"] < 10 and carton["displacement_m"][0] >= 0.05
    ctx = json.loads((tmp_path / "rollout.json").read_text())
    assert summary["snapshots"] == len(ctx["snapshots"]) == 4
    assert all((tmp_path / s["screenshot"]).exists() for s in ctx["snapshots"])


def test_errors_come_out_as_one_json_object_with_the_reason(tmp_path):
    """A plan that leaves the workspace exits 2 and, with --json, prints one object naming the violation."""
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps([{"type": "DESCEND", "delta_z": 1.0}]))
    code, out = _run(
        ["rollout", str(ROOT / "examples/scenes/carton.json"), str(bad), "--out", str(tmp_path / "o"), "--json"]
    )
    assert code == 2
    err = json.loads(out)
    assert (
        err["ok"] is False and err["error"] == "WorkspaceViolation" and "below the workspace minimum" in err["message"]
    )


def test_the_console_script_lists_its_commands():
    """`simpact --help` runs as a subprocess and lists rollout."""
    out = subprocess.run(
        [sys.executable, "-m", "simpact.cli.main", "--help"], capture_output=True, text=True, check=True
    )
    assert "rollout" in out.stdout


def test_import_simpact_imports_no_optional_dependency():
    """`import simpact` (and its CLI group) never imports Warp, torch, Ray or a VLM SDK."""
    code = (
        "import sys, simpact, simpact.cli.main, simpact.vlm; "
        "bad = [m for m in ('warp', 'torch', 'ray', 'openai', 'anthropic', 'google.genai') if m in sys.modules]; "
        "print(bad); sys.exit(1 if bad else 0)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr
