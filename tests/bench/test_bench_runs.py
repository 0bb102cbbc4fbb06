"""Benches that run real trials: a trial that raises is recorded and the others finish; a rerun resumes."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from simpact.bench.harness import run_bench
from simpact.bench.spec import BenchConfig, parse_methods
from simpact.cli.main import main
from simpact.worlds import registry


class Unplugged:
    """A world whose camera fails: observing raises, as a broken driver would."""

    instruction = "Push the white carton forward without toppling it."

    def observe(self):
        raise RuntimeError("the camera is unplugged")

    def execute(self, waypoints):
        raise AssertionError("never reached")

    def close(self):
        pass


def _flaky(task, seed=0):
    from simpact.lab.registry import make_world

    return Unplugged() if seed == 666 else make_world(task, seed)


@pytest.fixture
def flaky_world():
    registry.register("flaky", _flaky)
    yield "flaky"
    registry.unregister("flaky")


CHEAP = "simpact:k=1,k_max=1"  # one proposal, one rollout: the harness is under test, not the planner


def test_a_trial_that_raises_is_recorded_and_the_others_finish(flaky_world, tmp_path):
    """Seed 666's world raises when observed: its record carries the error, the next trial still runs to its
    verdict, and the report lists the error; a rerun skips both, --retry-errors reruns only the failed one."""
    config = BenchConfig(
        world=flaky_world,
        tasks=("non_toppling_push",),
        methods=parse_methods(CHEAP),
        seeds=(666, 100),
        rollout_workers=1,
    )
    s = run_bench(config, tmp_path)
    recs = {r["seed"]: r for r in map(json.loads, (tmp_path / "results.jsonl").read_text().splitlines())}
    assert s["ran"] == 2 and s["errors"] == 1 and set(recs) == {666, 100}
    bad, good = recs[666], recs[100]
    assert bad["error"] == {"type": "RuntimeError", "message": "the camera is unplugged"}
    assert bad["success"] is False and bad["failure"] == "error"
    assert good["error"] is None and good["attempts"] >= 1 and good["verdict"] is not None
    assert good["vlm"]["calls"] > 0 and good["rollouts"] >= 1 and good["seconds"]["total"] > 0
    assert "the camera is unplugged" in (tmp_path / "report" / "tables.md").read_text()

    args = [
        "bench",
        "--world",
        flaky_world,
        "--tasks",
        "non_toppling_push",
        "--methods",
        CHEAP,
        "--seeds",
        "666,100",
        "--rollout-workers",
        "1",
        "--out",
        str(tmp_path),
        "--json",
    ]
    again = CliRunner().invoke(main, args)
    assert again.exit_code == 0, again.output
    out = json.loads(again.output)
    assert (out["ran"], out["skipped"], out["trials"], out["errors"]) == (0, 2, 2, 1)
    retry = json.loads(CliRunner().invoke(main, [*args, "--retry-errors"]).output)
    assert (retry["ran"], retry["skipped"]) == (1, 1)
    lines = (tmp_path / "results.jsonl").read_text().splitlines()
    assert [json.loads(x)["seed"] for x in lines] == [666, 100, 666]


def test_a_bench_directory_of_another_configuration_is_refused_before_anything_runs(flaky_world, tmp_path):
    """The same --out with other planning attempts would mix two configurations' trials: refused, naming the fix."""
    run_bench(
        BenchConfig(world=flaky_world, tasks=("non_toppling_push",), methods=parse_methods(CHEAP), seeds=(666,)),
        tmp_path,
    )
    r = CliRunner().invoke(
        main,
        [
            "bench",
            "--world",
            flaky_world,
            "--tasks",
            "non_toppling_push",
            "--methods",
            CHEAP,
            "--seeds",
            "666",
            "--attempts",
            "1",
            "--out",
            str(tmp_path),
            "--json",
        ],
    )
    assert r.exit_code == 2 and "another configuration" in json.loads(r.output)["message"]


def test_a_recorded_bench_replays_each_trial_from_its_own_transcript_to_the_same_outcome(tmp_path):
    """--record writes each trial's exchanges to its run directory; a second bench with the replay backend, its
    transcript named per trial by {task} and {seed}, asks nothing new and ends with the same verdicts."""
    common = dict(tasks=("non_toppling_push",), methods=parse_methods(CHEAP), seeds=(100, 101), rollout_workers=1)
    first = run_bench(BenchConfig(record=True, **common), tmp_path / "a")
    runs = tmp_path / "a" / "runs" / "lab" / "non_toppling_push"
    transcripts = sorted(runs.glob("*/seed_*/transcript.jsonl"))
    assert [t.parent.name for t in transcripts] == ["seed_100", "seed_101"]
    assert all(len(t.read_text().splitlines()) >= 3 for t in transcripts)  # Q1, Q2, sampling, judging...
    method_dir = transcripts[0].parent.parent.name
    replayed = run_bench(
        BenchConfig(
            vlm="replay",
            vlm_options={"transcript": str(runs / method_dir / "seed_{seed}" / "transcript.jsonl")},
            **common,
        ),
        tmp_path / "b",
    )

    def verdicts(d):
        return {r["seed"]: r["success"] for r in map(json.loads, (d / "results.jsonl").read_text().splitlines())}

    assert replayed["errors"] == 0 and verdicts(tmp_path / "b") == verdicts(tmp_path / "a")
    assert first["trials"] == replayed["trials"] == 2
