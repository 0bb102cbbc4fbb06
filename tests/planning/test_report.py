"""The report as a researcher reads it: a table comparing the proposals, plots, the chosen plan in the paper's
vocabulary beside its parent, the VLM's own view of every call, verdicts as sentences, totals over every
invocation of a resumed run, and a page that stands alone by default. The runs are real lab runs with the
offline stand-in (K = 2, K_max = 3, a few seconds each)."""

from __future__ import annotations

import base64
import html
import io
import json
import re
from pathlib import Path

import pytest
from click.testing import CliRunner
from PIL import Image

from simpact.cli.main import main
from simpact.planning.report import INLINE_WIDTH_PX, load_run, render_report, write_report
from simpact.planning.report.calls import compact_json, gist
from simpact.planning.report.vocabulary import PaperAction, diff, paper_actions, to_paper

SMALL = ["--k", "2", "--k-max", "3", "--workers", "0"]


def _cli(args: list[str]) -> str:
    r = CliRunner().invoke(main, args)
    assert r.exit_code == 0, r.output
    return r.stdout


@pytest.fixture(scope="module")
def lab_obs(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("report") / "obs"
    _cli(["lab", "observe", "non_toppling_push", "--seed", "3", "--out", str(d), "--json"])
    return d


@pytest.fixture(scope="module")
def resumed(lab_obs) -> tuple[Path, str]:
    """A plan run interrupted after its calls and rollouts (result.json gone) and resumed: (run dir, the
    resumed invocation's summary line)."""
    run = lab_obs.parent / "run"
    _cli(["plan", str(lab_obs), "--out", str(run), *SMALL, "--json"])
    (run / "result.json").unlink()
    line = _cli(["plan", str(lab_obs), "--out", str(run), *SMALL])
    return run, line


@pytest.fixture(scope="module")
def page(resumed) -> str:
    return render_report(resumed[0])


@pytest.fixture(scope="module")
def demo_page(lab_obs) -> str:
    run = lab_obs.parent / "demo"
    _cli(["demo", "non_toppling_push", "--seed", "3", "--out", str(run), *SMALL, "--json"])
    return render_report(run)


def _section(page: str, title: str) -> str:
    start = page.index(f"<h3>{title}")
    end = page.find("<h3>", start + 4)
    return page[start : end if end > 0 else len(page)]


def test_the_report_opens_with_a_table_that_compares_every_proposal(resumed, page):
    """One row for the start and one per proposal: its origin, each object's simulated end pose and tilt, its
    verdict and score (a sample saying why Algorithm 1 did not judge it), and which one was chosen."""
    plan = load_run(resumed[0]).plans[0]
    table = _section(page, "proposals at a glance")
    rows = re.findall(r"<tr>(.*?)</tr>", table, re.S)
    assert len(rows) == 1 + 1 + len(plan.steps)  # the header, the start, every proposal
    assert "sampled" in table and "optimized, iteration 1 (the K_max-th)" in table
    name = plan.object_names()[0].replace("_", "_<wbr>")  # headers may break after an underscore
    assert f"{name} (x, y, z) cm" in table and f"{name} tilt (deg)" in table
    assert "Algorithm 1 judges optimized proposals" in table and "success" in table
    assert table.count("<b>chosen</b> (planned only)") == 1


def test_the_report_draws_each_objects_track_and_the_score_by_iteration(resumed, page):
    """Inline SVG plots: one per object (x, y, z and tilt over the actions, every rollout) and the scores."""
    plan = load_run(resumed[0]).plans[0]
    plots = re.findall(r"<img class='plot' src='data:image/svg\+xml;base64,([^']+)' alt='plot: ([^']+)'", page)
    captions = [c for _, c in plots]
    assert sum("position and tilt over the actions" in c for c in captions) == len(plan.object_names())
    assert any("score of each judged proposal by iteration" in c for c in captions)
    track = next(data for data, c in plots if "position and tilt" in c)
    svg = base64.b64decode(track).decode()
    assert svg.startswith("<svg") and "tilt (deg)" in svg and "http://www.w3.org/2000/svg" in svg


def test_the_chosen_plan_stands_in_the_papers_vocabulary_beside_its_parent(page):
    """The optimized plan's move/gripper_control actions read as GRASP, DESCEND, PUSH, LIFT beside the sample it
    came from, each changed parameter marked and its change given in cm."""
    part = _section(page, "the chosen plan beside its parent")
    assert "beside its parent #0 (sampled)" in part
    chosen_cells = re.findall(r"<tr><td>\d+</td><td>.*?</td><td>(.*?)</td>", part, re.S)
    assert chosen_cells and all(re.match(r"<code>[A-Z]+</code>", c) for c in chosen_cells)
    assert "optimizer: move(" in part and "<mark>" in part and re.search(r"d[xyz] [+-]\d+\.\d cm", part)


@pytest.mark.parametrize(
    "action, paper",
    [
        ({"type": "move", "delta_z": 0.05}, "LIFT(delta_z=+0.050)"),
        ({"type": "move", "delta_z": -0.12}, "DESCEND(delta_z=+0.120)"),
        ({"type": "move", "delta_x": 0.1, "delta_y": -0.02}, "PUSH(delta_x=+0.100, delta_y=-0.020)"),
        ({"type": "move", "delta_x": 0.1, "delta_z": 0.02}, "MOVE(delta_x=+0.100, delta_y=+0.000, delta_z=+0.020)"),
        ({"type": "move", "delta_yaw": 0.3}, "ROTATE(delta_yaw=+0.300)"),
        ({"type": "gripper_control", "width": 0.1}, "RELEASE()"),
        ({"type": "gripper_control", "width": 0.03}, "GRASP(width=+0.030)"),
        ({"type": "move", "delta_pitch": 0.2}, "move("),
    ],
)
def test_an_optimizer_action_reads_as_the_paper_action_it_equals(action, paper):
    """Pure +z is LIFT, pure -z DESCEND, pure xy PUSH, yaw only ROTATE, width 0.1 RELEASE, any other width GRASP;
    roll or pitch keeps the optimizer's word."""
    assert to_paper(action).text().startswith(paper)


def test_a_diff_words_the_chosen_plan_like_its_parent_and_marks_only_what_changed():
    """A sampled MOVE(0, 0, -0.1) beside the optimizer's move(dz=-0.1) is kept, not a DESCEND; a longer push is
    changed by its dx; an added lift is added."""
    parent = paper_actions([{"type": "MOVE", "delta_z": -0.1}, {"type": "PUSH", "delta_x": 0.1}, {"type": "RELEASE"}])
    chosen = paper_actions(
        [
            {"type": "move", "delta_z": -0.1},
            {"type": "move", "delta_x": 0.13},
            {"type": "gripper_control", "width": 0.1},
            {"type": "move", "delta_z": 0.05},
        ]
    )
    rows = diff(parent, chosen)
    assert [r.kind for r in rows] == ["same", "changed", "same", "added"]
    assert rows[0].chosen is not None and rows[0].chosen.type == "MOVE"
    assert rows[1].changes == pytest.approx({"delta_x": 0.03})
    assert diff([PaperAction("GRASP", {"width": 0.02})], [PaperAction("RELEASE")])[0].changes == pytest.approx(
        {"width": 0.08}
    )


def test_every_vlm_call_opens_to_its_images_its_full_prompt_and_its_reply_pretty_printed(resumed, page):
    """Each call's images are shown, its system prompt and text appear in full, its reply is indented JSON, and
    its one-line summary is cut at a word with an ellipsis, never mid-word."""
    run = resumed[0]
    calls = sorted((run / "calls").iterdir())
    assert calls
    summaries = re.findall(r"<details class='call'><summary>(.*?)</summary>", page, re.S)
    assert len(summaries) == len(calls)
    views = load_run(run).plans[0].calls
    for d, view, summary in zip(calls, views, summaries, strict=True):
        req = json.loads((d / "request.json").read_text())
        rep = json.loads((d / "reply.json").read_text())
        assert all(f'alt="{d.name}/{name}"' in page for name in req["images"])
        assert html.escape(req["text"]) in page and html.escape(req["system"]) in page
        assert html.escape(compact_json(rep["parsed"])) in page
        full = " ".join(gist(view).split())
        shown = html.unescape(summary.split(" — ", 1)[1]) if " — " in summary else ""
        if shown.endswith(" …"):
            assert full.startswith(shown[:-2]) and full[len(shown) - 2] == " "
        else:
            assert shown == full
    assert any("\n  " in html.unescape(p) for p in re.findall(r"<pre class='reply'>(.*?)</pre>", page, re.S))


def test_the_demo_and_its_verdicts_read_as_sentences_and_tables_never_json(demo_page):
    """The demo's outcome, the judge's and the world's verdicts and the world's measures are sentences and
    tables (no key of demo.json or attempt.json shows), with the simulated and real outcome side by side."""
    for key in ("world_verdict", "attempt_notes", "feedback_vlm", '"judge_success"'):
        assert key not in demo_page
    assert "The world (ground truth) says" in demo_page and "On the real outcome the judge says" in demo_page
    assert "the world&#x27;s measures" in demo_page or "the world's measures" in demo_page
    assert "real: observed after execution" in demo_page
    assert "plot: attempt 1: the simulated outcome of the executed plan beside the real one" in demo_page
    assert "<b>executed</b>" in _section(demo_page, "proposals at a glance")


def test_a_resumed_run_reports_totals_over_every_invocation(resumed, page):
    """The page counts every journaled call, however many invocations made them, and lists each invocation's
    seconds; the resumed command says how many calls the run holds and how many it answered from it."""
    run, line = resumed
    n_calls = len(list((run / "calls").glob("*/reply.json")))
    totals = page[page.index("<h2 id='totals'>") :]
    assert re.search(rf"<td><b>total</b></td><td><b>{n_calls}</b></td>", totals)
    assert "2 invocation(s) of this run" in totals
    resumed_calls = json.loads((run / "invocations.jsonl").read_text().splitlines()[1])["resumed_calls"]
    assert f"{n_calls} VLM calls in the run" in line and f"{resumed_calls} answered from the run directory" in line
    assert f"{n_calls - resumed_calls} not needed this time" in line


def test_the_default_report_stands_alone_with_images_at_the_stated_width(resumed):
    """Written inside the run directory the page still inlines every image, as JPEG at most 320 px wide, and
    says so; --link-images links the full-size files instead and is smaller."""
    run = resumed[0]
    path = write_report(run)
    text = path.read_text()
    srcs = re.findall(r'<img src="([^"]+)"', text)
    assert srcs and all(s.startswith("data:image/") for s in srcs)
    widths = {Image.open(io.BytesIO(base64.b64decode(s.split(",", 1)[1]))).width for s in srcs[:20]}
    assert max(widths) <= INLINE_WIDTH_PX == 320 and "at most 320 px wide" in text
    light = write_report(run, run / "light.html", link_images=True)
    links = re.findall(r'<img src="([^"]+)"', light.read_text())
    assert links and all((run / s).is_file() for s in links)
    assert light.stat().st_size < path.stat().st_size < 5_000_000
    assert f"(default: {INLINE_WIDTH_PX})" in CliRunner().invoke(main, ["report", "--help"]).stdout
