"""Where trials run: in this process or a local process pool (``local``), or as Ray tasks (``ray``).

Every executor calls ``on_record(record)`` in the calling thread as each trial finishes, in finishing order.
A trial that raises is recorded by ``run_trial`` itself; a trial whose process dies (or that Ray cannot run) is
recorded here with that error, and the others go on.

Ray: ``ray.init()`` connects to the cluster named by ``RAY_ADDRESS`` (else starts a local one); at most
``workers`` trials are in flight, each a task of one CPU. With ``ray_storage="copy"`` (the default) a worker runs
its trial in a folder of its own, starting from the run directory the head sends (a resumed trial), and sends the
finished run directory back as a tar archive, so no shared filesystem is needed; with ``"shared"`` it writes
straight into the bench directory, which must then be the same path on every node.
"""

from __future__ import annotations

import io
import multiprocessing as mp
import os
import shutil
import sys
import tarfile
import tempfile
import weakref
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any

from simpact.bench.spec import BenchConfig, TrialSpec
from simpact.bench.trial import error_record, run_trial
from simpact.core import stop
from simpact.planning.rollouts import kill_pool, watch_parent

OnRecord = Callable[[dict[str, Any]], None]


def _safe(spec: TrialSpec, bench_dir: str) -> dict[str, Any]:
    try:
        return run_trial(spec, bench_dir)
    except Exception as exc:  # noqa: BLE001 - the bench goes on; the trial is recorded with the error
        return error_record(spec, bench_dir, exc)


class TrialProcessDied(RuntimeError):
    """A trial's process died (a segfault in a native library, the out-of-memory killer) twice in a row."""


_POOLS: weakref.WeakSet[ProcessPoolExecutor] = weakref.WeakSet()


def _pool(workers: int) -> ProcessPoolExecutor:
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(["simpact.bench.trial"])
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=watch_parent, initargs=(os.getpid(),))
    _POOLS.add(pool)
    return pool


@stop.on_stop
def kill_trials() -> None:
    """Kill the trial processes in flight (their run directories resume) and the Ray tasks this bench started."""
    for pool in list(_POOLS):
        kill_pool(pool)
    ray = sys.modules.get("ray")
    if ray is not None and ray.is_initialized():
        ray.shutdown()


def run_local(specs: Sequence[TrialSpec], bench_dir: str | Path, workers: int, on_record: OnRecord) -> None:
    """One trial after another in this process (``workers`` 1), else a pool of ``workers`` processes
    (forkserver: a parent that rendered must not fork a GL context), at most ``workers`` trials in flight.

    A process that dies breaks the whole pool: the trials in flight then go back to the queue and run again in a
    fresh pool, each alone (their run directories resume); one that dies alone is recorded as
    ``TrialProcessDied`` and the bench goes on in parallel.
    """
    bench_dir = str(bench_dir)
    if workers <= 1 or len(specs) <= 1:
        for spec in specs:
            on_record(_safe(spec, bench_dir))
        return
    queue = list(specs)
    running: dict[Future, TrialSpec] = {}
    deaths: dict[str, int] = {}
    pool = _pool(workers)

    def suspect(spec: TrialSpec) -> bool:
        return deaths.get(spec.trial_id, 0) > 0

    def lost(spec: TrialSpec) -> None:
        deaths[spec.trial_id] = deaths.get(spec.trial_id, 0) + 1
        if deaths[spec.trial_id] >= 2:
            on_record(
                error_record(
                    spec,
                    bench_dir,
                    TrialProcessDied(
                        "the trial's process died twice (a crash in native code or the out-of-memory killer); "
                        "the other trials went on"
                    ),
                )
            )
        else:
            queue.insert(0, spec)

    try:
        while queue or running:
            while queue and len(running) < workers:
                if any(map(suspect, running.values())) or (running and suspect(queue[0])):
                    break  # a trial in flight at a death runs again alone: a second death is its own
                spec = queue.pop(0)
                try:
                    running[pool.submit(_safe, spec, bench_dir)] = spec
                except BrokenProcessPool:  # it broke since the last wait: the trial goes back to the queue
                    queue.insert(0, spec)
                    break
            if not running:  # the pool broke with nothing in flight: a fresh one takes the queue
                pool.shutdown(wait=False, cancel_futures=True)
                pool = _pool(workers)
                continue
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            broken = False
            for fut in done:
                spec = running.pop(fut)
                try:
                    on_record(fut.result())
                except BrokenProcessPool:
                    broken = True
                    lost(spec)
                except Exception as exc:  # noqa: BLE001 - e.g. a spec that does not pickle
                    on_record(error_record(spec, bench_dir, exc))
            if broken:
                for fut, spec in list(running.items()):
                    if fut.done() and fut.exception() is None:
                        on_record(fut.result())
                    else:
                        lost(spec)
                running.clear()
                pool.shutdown(wait=False, cancel_futures=True)
                pool = _pool(workers)
    except BaseException:
        for p in list(getattr(pool, "_processes", {}).values()):
            p.terminate()  # a kill of the bench stops its trials; their run directories resume
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown(wait=True)


# --- Ray -----------------------------------------------------------------------------------------------------
def _pack(directory: Path) -> bytes:
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz", compresslevel=1) as tar:
        tar.add(directory, arcname=".")
    return buf.getvalue()


def _unpack(data: bytes, directory: Path) -> None:
    """Replace ``directory`` with the archive's contents (unpacked beside it, then moved in place)."""
    tmp = directory.with_name(f".{directory.name}.incoming")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    with tarfile.open(fileobj=io.BytesIO(data), mode="r:gz") as tar:
        if hasattr(tarfile, "data_filter"):  # the data filter refuses links out of the archive (3.12, 3.11.4+)
            tar.extractall(tmp, filter="data")
        else:  # our own archive
            tar.extractall(tmp)  # noqa: S202
    shutil.rmtree(directory, ignore_errors=True)
    tmp.rename(directory)


def _ray_trial(spec_json: str, bench_dir: str | None, partial: bytes | None) -> tuple[dict[str, Any], bytes | None]:
    """A Ray task: the trial in ``bench_dir`` (shared storage) or in a temporary folder of the worker's own,
    seeded with ``partial`` (copy storage); returns the record and, for copy storage, the run directory."""
    spec = TrialSpec.model_validate_json(spec_json)
    if bench_dir is not None:
        return _safe(spec, bench_dir), None
    with tempfile.TemporaryDirectory(prefix="simpact-bench-") as tmp:
        root = Path(tmp) / spec.run_dir
        if partial is not None:
            _unpack(partial, root)
        rec = _safe(spec, tmp)
        return rec, _pack(root)


def run_ray(specs: Sequence[TrialSpec], bench_dir: str | Path, config: BenchConfig, on_record: OnRecord) -> None:
    from simpact._optional import require

    ray = require("ray", "ray")
    bench = Path(bench_dir).resolve()
    if not ray.is_initialized():
        ray.init(log_to_driver=False)
    remote = ray.remote(num_cpus=1, max_retries=0)(_ray_trial)
    queue = list(specs)
    running: dict[Any, TrialSpec] = {}

    def submit(spec: TrialSpec) -> None:
        if config.ray_storage == "shared":
            running[remote.remote(spec.model_dump_json(), str(bench), None)] = spec
        else:
            root = bench / spec.run_dir
            running[remote.remote(spec.model_dump_json(), None, _pack(root) if root.is_dir() else None)] = spec

    try:
        while queue or running:
            while queue and len(running) < max(1, config.workers):
                submit(queue.pop(0))
            done, _ = ray.wait(list(running), num_returns=1)
            for ref in done:
                spec = running.pop(ref)
                try:
                    rec, archive = ray.get(ref)
                    if archive is not None:
                        _unpack(archive, bench / spec.run_dir)
                    rec = {**rec, "run_dir": spec.run_dir}
                except Exception as exc:  # noqa: BLE001 - a task Ray could not run (a node lost, a worker killed)
                    rec = error_record(spec, bench, exc)
                on_record(rec)
    except BaseException:
        for ref in running:
            ray.cancel(ref, force=True)
        raise
