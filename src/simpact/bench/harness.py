"""``run_bench``: every trial of a ``BenchConfig`` not yet in ``results.jsonl``, on the chosen executor, with the
report written at the end; ``recompute``: the results and the report rebuilt from the run directories alone.

Bench directory::

    bench.json          the configuration of the last run (for reading; resuming needs only the command)
    results.jsonl       one record per finished trial, in finishing order (``simpact.bench.results``)
    runs/<world>/<task>/<method>/seed_<n>/   each trial's run directory (``simpact.bench.trial``)
    report/             tables.md, report.md, report.html, plots/ (``simpact.bench.report``)
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from simpact.bench.report import sort_records, write_report
from simpact.bench.results import RESULTS_NAME, ResultsLog, write_records
from simpact.bench.spec import BenchConfig, TrialSpec
from simpact.bench.trial import is_finished, record_from_run_dir
from simpact.core.io import read_json
from simpact.errors import ConfigError


def _check_dirs(specs: list[TrialSpec], bench: Path) -> None:
    """Refuse, before anything runs, a bench directory whose run directories hold other configurations."""
    clash = []
    for s in specs:
        meta = read_json(bench / s.run_dir / "trial.json")
        if meta is not None and meta.get("config_hash") != s.config_hash():
            clash.append(s.trial_id)
    if clash:
        raise ConfigError(
            f"{bench} holds {len(clash)} trial(s) run with another configuration (first: {clash[0]}); "
            "use another --out, or the same options as before"
        )


def run_bench(
    config: BenchConfig, bench_dir: str | Path, progress: Callable[[str], None] | None = None
) -> dict[str, Any]:
    """Run what is missing of ``config`` in ``bench_dir`` and write the report. A trial already in the results
    is skipped (with ``retry_errors``, one that raised is run again); a trial whose run directory finished but
    whose record was never written is recorded from its directory without running again."""
    from simpact.bench.provenance import provenance

    say = progress or (lambda m: None)
    bench = Path(bench_dir)
    bench.mkdir(parents=True, exist_ok=True)
    specs = config.trial_specs(provenance())
    _check_dirs(specs, bench)
    (bench / "bench.json").write_text(json.dumps(config.model_dump(mode="json"), indent=1), encoding="utf-8")
    log = ResultsLog(bench)
    done = log.records()
    todo, skipped = [], 0
    for s in specs:
        rec = done.get(s.trial_id)
        if rec is not None and not (config.retry_errors and rec.get("error")):
            skipped += 1
        elif rec is None and is_finished(bench / s.run_dir) and not config.retry_errors:
            log.append(record_from_run_dir(bench / s.run_dir, bench))
            skipped += 1
        else:
            if rec is not None:  # retrying an error: the old outcome goes, the run directory resumes
                (bench / s.run_dir / "outcome.json").unlink(missing_ok=True)
            todo.append(s)
    say(
        f"{len(specs)} trials: {skipped} finished before, {len(todo)} to run on {config.executor} "
        f"with {config.workers} worker(s)"
    )
    t0 = time.perf_counter()
    n = 0

    def on_record(rec: dict[str, Any]) -> None:
        nonlocal n
        n += 1
        log.append(rec)
        outcome = "success" if rec["success"] else (rec.get("failure") or "failure")
        say(f"[{n}/{len(todo)}] {rec['trial']}: {outcome} ({rec['seconds'].get('total', 0.0):.1f} s)")

    if config.executor == "ray":
        from simpact.bench.executors import run_ray

        run_ray(todo, bench, config, on_record)
    else:
        from simpact.bench.executors import run_local
        from simpact.bench.worlds import close_held

        try:
            run_local(todo, bench, config.workers, on_record)
        finally:
            close_held()  # the world the in-process trials reset across seeds
    wall = time.perf_counter() - t0
    records = [r for r in log.records().values() if r["trial"] in {s.trial_id for s in specs}]
    paths = write_report(bench, records)
    return {
        **_summary(records),
        "ran": n,
        "skipped": skipped,
        "wall_s": round(wall, 2),
        "out": str(bench),
        "report": paths,
    }


def _summary(records: list[dict[str, Any]]) -> dict[str, Any]:
    by: dict[str, dict[str, dict[str, int]]] = {}
    for r in sort_records(records):
        cell = by.setdefault(r["task"], {}).setdefault(r["method"], {"successes": 0, "trials": 0})
        cell["trials"] += 1
        cell["successes"] += bool(r["success"])
    return {
        "trials": len(records),
        "successes": sum(bool(r["success"]) for r in records),
        "errors": sum(1 for r in records if r.get("error")),
        "by_task": by,
    }


def recompute(bench_dir: str | Path) -> dict[str, Any]:
    """Rebuild ``results.jsonl`` (as ``results.recomputed.jsonl``; the original is left as it is) and the report
    from the finished run directories under ``bench_dir/runs`` alone."""
    bench = Path(bench_dir)
    roots = sorted({p.parent for p in (bench / "runs").rglob("outcome.json")}) if (bench / "runs").is_dir() else []
    if not roots:
        raise ConfigError(f"{bench} holds no finished trial (runs/**/outcome.json); is it a bench directory?")
    records = sort_records([record_from_run_dir(r, bench) for r in roots])
    path = write_records(bench / RESULTS_NAME.replace(".jsonl", ".recomputed.jsonl"), records)
    paths = write_report(bench, records)
    return {**_summary(records), "results": str(path), "out": str(bench), "report": paths}
