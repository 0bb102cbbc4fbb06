"""The tiny bench (two tasks, two methods, two trials, the offline stand-in) end to end: every table and plot,
a kill mid-way and a rerun that completes identically without repeating a trial, --recompute, and Ray's
executor giving the local executor's results. Slow: each bench runs eight real lab trials (about 2 min here)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from simpact.bench.results import outcome_view

pytestmark = pytest.mark.slow

TASKS = "non_toppling_push,avoid_obstacle"  # the fastest lab tasks
METHODS = "simpact:k=2,no_optimizer:k=2"  # small K: the harness is under test, not the planner
ARGS = ["--tasks", TASKS, "--methods", METHODS, "--trials", "2", "--vlm", "offline", "--rollout-workers", "1"]


def _bench(out: Path, *extra: str, wait: bool = True) -> subprocess.Popen | dict:
    cmd = [sys.executable, "-m", "simpact.cli.main", "bench", *ARGS, "--out", str(out), "--json", *extra]
    p = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True, env={**os.environ}
    )
    if not wait:
        return p
    stdout, stderr = p.communicate(timeout=900)
    assert p.returncode == 0, stderr[-3000:]
    return json.loads(stdout.strip().splitlines()[-1])


def _records(out: Path) -> list[dict]:
    return [json.loads(x) for x in (out / "results.jsonl").read_text().splitlines()]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench") / "reference"
    t = time.perf_counter()
    summary = _bench(out, "--workers", "2")
    print(f"tiny bench: {time.perf_counter() - t:.0f} s wall, {summary['successes']}/{summary['trials']} succeeded")
    return out, summary


def test_the_tiny_bench_writes_every_table_and_plot(reference):
    """Eight records, one per trial, each with its run directory; the report's tables and four plots."""
    out, summary = reference
    recs = _records(out)
    assert summary["trials"] == 8 and summary["ran"] == 8 and summary["errors"] == 0
    assert len({r["trial"] for r in recs}) == 8
    for r in recs:
        assert (out / r["run_dir"] / "outcome.json").is_file() and r["vlm"]["calls"] > 0 and r["verdict"] is not None
        assert set(r["seconds"]) == {
            "construction",
            "sampling",
            "rollout",
            "optimization",
            "judging",
            "execution",
            "overhead",
            "total",
        }
        assert r["provenance"]["simpact"] and r["config"]["planner"]["k"] == 2
    md = (out / "report" / "report.md").read_text()
    for title in (
        "Success per task and method",
        "VLM calls, tokens and cost",
        "Outcomes and failure categories",
        "Simulation versus world",
        "Computation time per trial",
        "What produced these results",
    ):
        assert f"### {title}" in md
    assert "offline (the deterministic offline stand-in, not a VLM)" in md
    assert sorted(p.name for p in (out / "report" / "plots").iterdir()) == [
        "agreement.png",
        "failures.png",
        "success.png",
        "time.png",
    ]
    assert (out / "report" / "report.html").stat().st_size > 20_000


def test_a_bench_killed_mid_way_reruns_to_the_same_results_without_repeating_a_trial(reference, tmp_path):
    """Killed (SIGKILL to the whole process group) after its second record, the same command completes the
    bench: each trial is recorded once, the trials finished before the kill are not run again, and every record
    and the outcome tables equal the uninterrupted bench's."""
    ref_out, _ = reference
    out = tmp_path / "killed"
    p = _bench(out, wait=False)
    deadline = time.time() + 600
    while time.time() < deadline and p.poll() is None:
        if (out / "results.jsonl").is_file() and len((out / "results.jsonl").read_text().splitlines()) >= 2:
            break
        time.sleep(0.5)
    assert p.poll() is None, "the bench ended before it could be killed"
    os.killpg(p.pid, signal.SIGKILL)
    p.wait()
    before = {r["trial"]: (out / r["run_dir"] / "outcome.json").stat().st_mtime_ns for r in _records(out)}
    assert 2 <= len(before) < 8
    summary = _bench(out, "--workers", "2")
    recs = _records(out)
    assert summary["skipped"] == len(before) and summary["ran"] == 8 - len(before)
    assert sorted(r["trial"] for r in recs) == sorted({r["trial"] for r in recs}) and len(recs) == 8
    for r in recs:
        if r["trial"] in before:
            assert (out / r["run_dir"] / "outcome.json").stat().st_mtime_ns == before[r["trial"]]
            assert r["sessions"] == 1
    ref = {r["trial"]: outcome_view(r) for r in _records(ref_out)}
    assert {r["trial"]: outcome_view(r) for r in recs} == ref
    assert (out / "report" / "tables.md").read_bytes() == (ref_out / "report" / "tables.md").read_bytes()


def test_recompute_rebuilds_the_tables_from_the_run_directories(reference, tmp_path):
    """The run directories alone (results.jsonl and the report removed) give the same records and tables."""
    import shutil

    ref_out, _ = reference
    copy = tmp_path / "copy"
    shutil.copytree(ref_out / "runs", copy / "runs")
    r = subprocess.run(
        [sys.executable, "-m", "simpact.cli.main", "bench", "--recompute", str(copy), "--json"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    again = {x["trial"]: x for x in map(json.loads, (copy / "results.recomputed.jsonl").read_text().splitlines())}
    ref = {x["trial"]: x for x in _records(ref_out)}
    assert again == ref
    assert (copy / "report" / "tables.md").read_bytes() == (ref_out / "report" / "tables.md").read_bytes()


def test_the_ray_executor_gives_the_local_executors_results(reference, tmp_path):
    """A local Ray (two trials at once, run directories copied to and from the workers) writes the same records
    and byte-identical outcome tables."""
    pytest.importorskip("ray")
    ref_out, _ = reference
    out = tmp_path / "ray"
    summary = _bench(out, "--executor", "ray", "--workers", "2")
    assert summary["ran"] == 8 and summary["errors"] == 0
    ref = {r["trial"]: outcome_view(r) for r in _records(ref_out)}
    assert {r["trial"]: outcome_view(r) for r in _records(out)} == ref
    assert (out / "report" / "tables.md").read_bytes() == (ref_out / "report" / "tables.md").read_bytes()
    assert all((out / r["run_dir"] / "attempt_1" / "scene" / "scene.json").is_file() for r in _records(out))
