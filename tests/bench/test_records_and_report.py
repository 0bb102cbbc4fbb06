"""Trial records from run directories alone, the results file, and the report's tables and plots."""

from __future__ import annotations

import base64
import json
import re

import numpy as np
import pytest

from simpact.bench.harness import recompute
from simpact.bench.report import write_report
from simpact.bench.results import ResultsLog
from simpact.bench.trial import record_from_run_dir

from .helpers import write_trial


def test_a_record_reads_success_failure_timings_and_vlm_use_from_the_run_directory(tmp_path):
    """Success is the world's verdict after the last executed attempt; the paper's time rows add up to the wall
    time (overhead the rest); calls, tokens and cost are summed over the journaled replies."""
    root = write_trial(
        tmp_path,
        "pivoting",
        "simpact",
        100,
        [{"sim": False, "world": False}, {"sim": True, "world": True}],
        calls=[
            {"input_tokens": 100, "output_tokens": 20, "cost_usd": 0.01, "model": "m1"},
            {"input_tokens": 50, "output_tokens": 5, "cost_usd": 0.002, "model": "m1"},
            {"error": "VLMError"},
        ],
    )
    r = record_from_run_dir(root, tmp_path)
    assert r["success"] is True and r["failure"] is None and r["attempts"] == 2
    assert r["sim_vs_world"] == [
        {"attempt": 1, "sim": False, "world": False},
        {"attempt": 2, "sim": True, "world": True},
    ]
    assert r["seconds"] == {
        "construction": 2.0,
        "sampling": 1.0,
        "rollout": 3.0,
        "optimization": 0.5,
        "judging": 0.5,
        "execution": 1.0,
        "overhead": 1.0,
        "total": 9.0,
    }
    v = r["vlm"]
    assert (v["calls"], v["failed_calls"], v["input_tokens"], v["output_tokens"]) == (2, 1, 150, 25)
    assert v["cost_usd"] == pytest.approx(0.012) and v["models"] == ["m1"] and v["backend"] == "offline"
    assert r["run_dir"] == "runs/lab/pivoting/simpact/seed_100" and r["config"]["planner"]["k"] == 10


@pytest.mark.parametrize(
    "attempts, error, notes, category",
    [
        ([{"sim": True, "world": False}], None, None, "sim-world disagreement"),
        (
            [{"sim": True, "world": False, "note": "execution failed: waypoint 3: IK found no joint solution"}],
            None,
            None,
            "execution",
        ),
        ([{"sim": False, "world": False}], None, None, "planning"),
        ([{"sim": False, "world": "skip", "note": "no feasible plan"}], None, None, "planning"),
        (
            [{"sim": True, "world": False, "note": "execution failed: the ground truth diverged"}],
            None,
            None,
            "world fault",
        ),
        ([], {"type": "PerceptionError", "message": "no object above the table"}, None, "perception"),
        ([], {"type": "RuntimeError", "message": "boom"}, None, "error"),
        (
            [{"sim": True, "world": False}, {"sim": None, "world": "skip"}],
            None,
            ["judged", "stopped: max_calls=10"],
            "stopped",
        ),
    ],
)
def test_failures_are_categorised_from_the_records(tmp_path, attempts, error, notes, category):
    """Perception (no scene), planning (no plan its simulation judged successful), execution (the world could not
    carry the plan out), sim-world disagreement (judged successful in simulation, failed in the world); a world's
    diverged simulation, a budget's stop and a raise apart from them."""
    r = record_from_run_dir(
        write_trial(tmp_path, "pivoting", "simpact", 100, attempts, error=error, notes=notes), tmp_path
    )
    assert r["success"] is False and r["failure"] == category


def test_a_world_without_a_verdict_falls_back_on_the_judge(tmp_path):
    r = record_from_run_dir(
        write_trial(tmp_path, "push", "simpact", 100, [{"sim": True, "world": None, "judge": True}]), tmp_path
    )
    assert r["success"] is True and r["sim_vs_world"] == [{"attempt": 1, "sim": True, "world": None}]


def test_a_results_line_cut_by_a_kill_is_dropped_and_the_last_record_of_a_trial_counts(tmp_path):
    log = ResultsLog(tmp_path)
    log.append({"trial": "a", "success": False})
    log.append({"trial": "b", "success": True})
    log.append({"trial": "a", "success": True})
    with open(log.path, "a") as f:
        f.write('{"trial": "c", "succ')
    again = ResultsLog(tmp_path)
    assert again.path.read_text().endswith("\n")
    assert again.records() == {"a": {"trial": "a", "success": True}, "b": {"trial": "b", "success": True}}


def _bench(tmp_path, backend="offline"):
    for task in ("avoid_obstacle", "pivoting"):
        for i, method in enumerate(("simpact", "no_optimizer", "simpact:k=3", "cem")):
            for seed in (100, 101):
                ok = (seed + i) % 2 == 0
                write_trial(
                    tmp_path,
                    task,
                    method,
                    seed,
                    [{"sim": True, "world": ok}],
                    vlm=backend,
                    calls=[{"input_tokens": 10, "output_tokens": 2, "model": "m"}],
                )
    write_trial(
        tmp_path, "pivoting", "no_sampler", 100, [], error={"type": "RuntimeError", "message": "boom"}, vlm=backend
    )
    return [record_from_run_dir(p.parent, tmp_path) for p in sorted(tmp_path.rglob("outcome.json"))]


def test_the_report_has_every_table_and_plot_labelled_with_its_backend(tmp_path):
    """tables.md: success (Wilson intervals) and its main, ablation and K views, VLM use, failures, sim vs world,
    errors; report.md adds time and provenance; report.html embeds the four plots and loads nothing."""
    records = _bench(tmp_path)
    paths = write_report(tmp_path, records)
    tables = open(paths["tables"]).read()
    for title in (
        "Success per task and method",
        "Main table",
        "Ablation table",
        "Sampling length K",
        "VLM calls, tokens and cost",
        "Outcomes and failure categories",
        "Simulation versus world",
        "Trials that raised",
    ):
        assert f"### {title}" in tables, title
    assert tables.count("offline (the deterministic offline stand-in, not a VLM)") >= 7
    assert "| pivoting | 1/2 (50 %, [9, 91]) |" in tables  # simpact: seeds 100 ok, 101 not
    header = next(line for line in tables.splitlines() if line.startswith("| task | simpact"))
    assert header == "| task | simpact | simpact:k=3 | no_sampler | no_optimizer | cem |"  # the paper's order
    md = open(paths["markdown"]).read()
    assert "### Computation time per trial" in md and "| construction | 2.0 ± 0.0 |" in md
    assert "### What produced these results" in md and "abc" in md
    page = open(paths["html"]).read()
    pngs = re.findall(r"src='data:image/png;base64,([A-Za-z0-9+/=]+)'", page)
    assert len(pngs) == 4 and all(base64.b64decode(p)[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)
    assert "http://" not in page and "https://" not in page
    assert sorted(p.name for p in (tmp_path / "report" / "plots").iterdir()) == [
        "agreement.png",
        "failures.png",
        "success.png",
        "time.png",
    ]


def test_a_real_backend_is_named_with_its_model_and_never_called_a_stand_in(tmp_path):
    tables = open(write_report(tmp_path, _bench(tmp_path, backend="gemini:gemini-2.5-flash"))["tables"]).read()
    assert "Backend: gemini:gemini-2.5-flash (model m)" in tables and "stand-in" not in tables


def test_recompute_rebuilds_the_same_records_and_tables_from_the_run_directories_alone(tmp_path):
    records = _bench(tmp_path)
    first = open(write_report(tmp_path, records)["tables"]).read()
    out = recompute(tmp_path)
    assert open(out["report"]["tables"]).read() == first
    lines = [json.loads(x) for x in open(out["results"]).read().splitlines()]
    assert sorted(r["trial"] for r in lines) == sorted(r["trial"] for r in records) and len(lines) == 17


def test_the_plots_draw_ten_of_ten_and_none_of_ten(tmp_path):
    """Ten successes of ten and none of ten, as the rigid acceptance bench had: its report died on a negative error
    bar (a Wilson bound of 0.9999999999999999)."""
    from simpact.bench.report import plots

    for seed in range(100, 110):
        write_trial(tmp_path, "bowl_stacking", "simpact", seed, [{"sim": True, "world": True}])
        write_trial(tmp_path, "bowl_stacking", "cem", seed, [{"sim": True, "world": False}])
    records = [record_from_run_dir(p.parent, tmp_path) for p in sorted(tmp_path.rglob("outcome.json"))]
    assert len(records) == 20
    assert plots(records)["success"]


def _with_truth(root, perceived_at, size=(0.04, 0.04, 0.04)):
    """Ground truth (a cube at x = 0 in a world whose table frame is shifted by 0.6 m) and a first perceived scene."""
    (root / "ground_truth.json").write_text(
        json.dumps(
            {
                "objects": [
                    {"name": "cube", "position_m": [0.0, 0.0, 0.02], "quat_wxyz": [1, 0, 0, 0], "size_m": [0.04] * 3}
                ]
            }
        )
    )
    (root / "attempt_1" / "scene").mkdir(parents=True, exist_ok=True)
    pose = {"position": [perceived_at + 0.6, 0.0, 0.02], "quat_wxyz": [1, 0, 0, 0]}
    (root / "attempt_1" / "scene" / "scene.json").write_text(
        json.dumps({"objects": [{"name": "blue_cube", "pose": pose, "size_m": list(size)}]})
    )
    T = np.eye(4)
    T[0, 3] = -0.6
    (root / "attempt_1" / "frame.json").write_text(json.dumps({"T_world_table": T.tolist()}))


@pytest.mark.parametrize(
    "offset_m, size, category",
    [
        (0.002, (0.04, 0.04, 0.04), "sim-world disagreement"),
        (0.025, (0.04, 0.04, 0.04), "perception"),
        (0.0, (0.04, 0.04, 0.07), "perception"),
        (0.05, (0.04, 0.04, 0.04), "perception"),
    ],
)
def test_a_plan_that_failed_in_the_world_is_split_by_the_ground_truth(tmp_path, offset_m, size, category):
    """With the world's ground truth recorded, a plan judged successful in simulation that failed in the world is
    a perception failure when the first perceived scene was off (position 1.5 cm, size 1.5 cm, or missed: 3 cm),
    else a sim-world disagreement."""
    root = write_trial(tmp_path, "pivoting", "simpact", 100, [{"sim": True, "world": False}])
    _with_truth(root, offset_m, size)
    r = record_from_run_dir(root, tmp_path)
    assert r["failure"] == category
    assert r["perception_check"]["off"] is (category == "perception")
