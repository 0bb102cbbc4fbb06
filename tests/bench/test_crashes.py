"""A trial whose process dies (a crash in native code) is recorded as such and the bench goes on in parallel."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

CRASHY = """
import os


class Crashy:
    instruction = "Push the white carton forward without toppling it."

    def __init__(self, seed):
        self.seed = seed

    def observe(self):
        if self.seed == 666:
            os._exit(3)  # the process dies as in a segfault: no exception, no cleanup
        raise RuntimeError(f"seed {self.seed}: the camera is unplugged")

    def execute(self, waypoints):
        raise AssertionError("never reached")

    def close(self):
        pass


def make(task, seed=0):
    return Crashy(seed)
"""


def _world_package(root: Path) -> Path:
    """A module and a dist-info whose entry point registers world 'crashy', as a third-party package would."""
    root.mkdir()
    (root / "crashy_world.py").write_text(CRASHY)
    info = root / "crashy_world-0.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: crashy-world\nVersion: 0.0\n")
    (info / "entry_points.txt").write_text("[simpact.worlds]\ncrashy = crashy_world:make\n")
    return root


def test_a_trial_whose_process_dies_is_recorded_and_the_others_keep_their_own_outcome(tmp_path):
    """Seed 666 kills its process (breaking the pool) every time; run again alone it dies again and is recorded
    as TrialProcessDied, while seeds 100 and 101, in flight or not, are recorded with their own errors."""
    pkg = _world_package(tmp_path / "pkg")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(pkg), os.environ.get("PYTHONPATH", "")])}
    out = tmp_path / "bench"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "simpact.cli.main",
            "bench",
            "--world",
            "crashy",
            "--tasks",
            "push",
            "--seeds",
            "666,100,101",
            "--workers",
            "2",
            "--out",
            str(out),
            "--json",
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    recs = {x["seed"]: x for x in map(json.loads, (out / "results.jsonl").read_text().splitlines())}
    assert sorted(recs) == [100, 101, 666] and len((out / "results.jsonl").read_text().splitlines()) == 3
    assert recs[666]["error"]["type"] == "TrialProcessDied"
    for seed in (100, 101):
        assert recs[seed]["error"] == {"type": "RuntimeError", "message": f"seed {seed}: the camera is unplugged"}
    assert json.loads(r.stdout)["errors"] == 3


def test_a_pool_that_breaks_between_two_submissions_loses_no_trial(monkeypatch, tmp_path):
    """submit() raising BrokenProcessPool (the pool died since the last wait) puts the trial back in the queue
    for a fresh pool instead of ending the bench."""
    from concurrent.futures import Future
    from concurrent.futures.process import BrokenProcessPool
    from types import SimpleNamespace

    from simpact.bench import executors

    class Pool:
        made = 0

        def __init__(self):
            Pool.made += 1
            self.first, self.submits = Pool.made == 1, 0

        def submit(self, fn, spec, bench_dir):
            self.submits += 1
            if self.first and self.submits >= 2:  # a broken pool refuses every submission
                raise BrokenProcessPool("a worker died")
            fut: Future = Future()
            fut.set_result({"trial_id": spec.trial_id})
            return fut

        def shutdown(self, wait=True, cancel_futures=False):
            pass

    monkeypatch.setattr(executors, "_pool", lambda workers: Pool())
    monkeypatch.setattr(executors, "kill_pool", lambda pool: None)
    got = []
    specs = [SimpleNamespace(trial_id=t) for t in "abc"]
    executors.run_local(specs, tmp_path, 2, lambda rec: got.append(rec["trial_id"]))
    assert sorted(got) == ["a", "b", "c"] and Pool.made == 2
