"""Parallel rollouts: a process pool whose workers rebuild the simulator from the ``SceneSpec`` they are sent.

The scene, not a simulator, crosses the process boundary; each worker keeps one simulator per scene (keyed by the
scene JSON's hash) and renders its own screenshots. ``workers <= 1`` runs in the calling process. Finished rollouts
are saved in the run directory and reloaded from it on resume.
"""

from __future__ import annotations

import atexit
import hashlib
import multiprocessing as mp
import os
import time
from collections.abc import Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
from pathlib import Path
from typing import Literal

from simpact.core import stop
from simpact.core.scene import SceneSpec
from simpact.core.types import Waypoint
from simpact.planning.rundir import RunDir, rollout_key, save_rollout_dir
from simpact.sim.protocol import RecordOptions, Rollout

StartMethod = Literal["fork", "forkserver", "spawn"]

_SIMS: dict[str, object] = {}  # per process: scene hash -> simulator


def _simulator(scene_json: str, base_dir: str | None):
    key = hashlib.sha256(f"{base_dir}|{scene_json}".encode()).hexdigest()
    sim = _SIMS.get(key)
    if sim is None:
        from simpact.sim.factory import make_simulator

        if len(_SIMS) >= 4:  # a replanning run builds new scenes: keep memory bounded
            for old in list(_SIMS.values()):
                old.close()  # type: ignore[attr-defined]
            _SIMS.clear()
        scene = SceneSpec.model_validate_json(scene_json).model_copy(update={"base_dir": base_dir})
        sim = _SIMS[key] = make_simulator(scene)
    return sim


def _run_one(
    scene_json: str,
    base_dir: str | None,
    waypoints: list[Waypoint],
    record: RecordOptions,
    save: tuple[str, str, list[str], str, str | None] | None,
) -> Rollout:
    """Worker entry: roll out, and write the rollout directory here, in parallel, when ``save`` is given."""
    sim = _simulator(scene_json, base_dir)
    r = sim.rollout(sim.initial_state(), waypoints, record)
    if save is not None:
        d, key, names, timestamp, animation = save
        save_rollout_dir(Path(d), key, r, names, timestamp, animation)
    return r


def default_workers() -> int:
    return max(1, min(4, os.cpu_count() or 1))


class RolloutRunner:
    """Rolls out many waypoint sequences on one scene, in parallel, resuming from the run directory."""

    def __init__(
        self,
        scene: SceneSpec,
        record: RecordOptions,
        *,
        workers: int = 0,
        start_method: StartMethod = "forkserver",
        run: RunDir | None = None,
        animation: str | None = "gif",
    ):
        self.scene, self.record, self.run, self.animation = scene, record, run, animation
        self.workers = workers
        self.start_method = start_method
        self._scene_json = scene.model_dump_json()
        self._pool: Executor | None = None
        self.count = 0  # rollouts simulated (not resumed)
        self.resumed = 0
        self.seconds = 0.0  # wall time spent waiting for rollouts
        self.dirs: dict[int, str] = {}

    def _executor(self) -> Executor | None:
        if self.workers <= 1:
            return None
        if self._pool is None:
            self._pool = shared_pool(self.workers, self.start_method)
        return self._pool

    def run_many(self, jobs: Sequence[Sequence[Waypoint]]) -> list[tuple[Rollout, str | None]]:
        """One ``(rollout, run-dir path or None)`` per job, in order."""
        t0 = time.perf_counter()
        keys = [rollout_key(self.scene, w, self.record) for w in jobs]
        out: list[Rollout | None] = [self.run.finished_rollout(k) if self.run is not None else None for k in keys]
        todo = [i for i, r in enumerate(out) if r is None]
        self.resumed += len(jobs) - len(todo)
        base = self.scene.base_dir
        names = self.scene.object_names
        saves: dict[int, tuple | None] = {}
        for i in todo:
            saves[i] = (
                None
                if self.run is None
                else (str(self.run.reserve_rollout_dir()), keys[i], names, self.run.timestamp, self.animation)
            )
        pool = self._executor() if len(todo) > 1 else None
        if pool is not None:
            futs = {
                i: pool.submit(_run_one, self._scene_json, base, list(jobs[i]), self.record, saves[i]) for i in todo
            }
            results = {i: f.result() for i, f in futs.items()}
        else:
            results = {i: _run_local(self.scene, list(jobs[i]), self.record, saves[i]) for i in todo}
        dirs: list[str | None] = [None] * len(jobs)
        for i, r in results.items():
            out[i] = r
            self.count += 1
            if self.run is not None and (save := saves[i]) is not None:
                self.run.register_rollout(keys[i], Path(save[0]), r)
        if self.run is not None:
            for i, k in enumerate(keys):
                d = self.run.rollout_dir(k)
                dirs[i] = str(d.relative_to(self.run.root)) if d is not None else None
        self.seconds += time.perf_counter() - t0
        return [(r, d) for r, d in zip(out, dirs, strict=True)]  # type: ignore[misc]

    def close(self) -> None:
        self._pool = None  # the shared pool stays up for the next plan (replanning, benchmarks)


def run_scenes(
    scenes: Sequence[SceneSpec],
    waypoints: Sequence[Waypoint],
    record: RecordOptions,
    *,
    workers: int = 0,
    start_method: StartMethod = "forkserver",
) -> list[Rollout]:
    """The same waypoints rolled out on each scene (variants of one scene: identification), in parallel through
    the shared pool when ``workers > 1``; nothing is saved. One rollout per scene, in order."""
    pool = shared_pool(workers, start_method) if workers > 1 and len(scenes) > 1 else None
    if pool is None:
        return [_run_local(s, list(waypoints), record, None) for s in scenes]
    futs = [pool.submit(_run_one, s.model_dump_json(), s.base_dir, list(waypoints), record, None) for s in scenes]
    return [f.result() for f in futs]


_POOLS: dict[tuple[int, str], ProcessPoolExecutor] = {}


def shared_pool(workers: int, start_method: StartMethod) -> ProcessPoolExecutor:
    """One process pool per (workers, start method) for the whole process; its workers keep their simulators.

    "forkserver" (the default) is safe after the parent has rendered (EGL/OSMesa contexts do not survive a fork;
    a forked child may hang in the GL driver) but, as with "spawn", a script must guard its entry point with
    ``if __name__ == "__main__":``. "fork" is the fastest to start and safe only if the parent never rendered.
    """
    key = (workers, start_method)
    pool = _POOLS.get(key)
    if pool is None or getattr(pool, "_broken", False):
        ctx = mp.get_context(start_method)
        if start_method == "forkserver":
            ctx.set_forkserver_preload(["simpact.sim.factory", "simpact.sim.mujoco"])
        pool = _POOLS[key] = ProcessPoolExecutor(
            max_workers=workers, mp_context=ctx, initializer=watch_parent, initargs=(os.getpid(),)
        )
    return pool


def shutdown_pools() -> None:
    for pool in _POOLS.values():
        pool.shutdown(wait=True, cancel_futures=True)
    _POOLS.clear()


@stop.on_stop
def kill_pools() -> None:
    """Kill every rollout worker now (a stopped run must not wait for a minutes-long MPM rollout)."""
    for pool in _POOLS.values():
        kill_pool(pool)
    _POOLS.clear()


def kill_pool(pool: ProcessPoolExecutor) -> None:
    """Terminate a process pool's workers and drop its queued work."""
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        proc.terminate()
    pool.shutdown(wait=False, cancel_futures=True)


def watch_parent(pid: int, period_s: float = 1.0) -> None:
    """A pool worker's initializer: a daemon thread that ends the worker once process ``pid`` (the one that made
    the pool; with forkserver not the worker's own parent) has gone, however it went (even SIGKILL)."""
    import threading

    def watch() -> None:
        while True:
            time.sleep(period_s)
            try:
                os.kill(pid, 0)
            except ProcessLookupError:
                os._exit(1)
            except PermissionError:
                pass

    threading.Thread(target=watch, name="simpact-watch-parent", daemon=True).start()


atexit.register(shutdown_pools)


_LOCAL: dict[int, object] = {}


def _run_local(scene: SceneSpec, waypoints: list[Waypoint], record: RecordOptions, save) -> Rollout:
    """In-process rollout on a simulator cached for this scene object (keeps mesh paths relative to base_dir)."""
    sim = _LOCAL.get(id(scene))
    if sim is None or getattr(sim, "scene", None) is not scene:
        from simpact.sim.factory import make_simulator

        for old in _LOCAL.values():
            old.close()  # type: ignore[attr-defined]
        _LOCAL.clear()
        sim = _LOCAL[id(scene)] = make_simulator(scene)
    r = sim.rollout(sim.initial_state(), waypoints, record)  # type: ignore[attr-defined]
    if save is not None:
        d, key, names, timestamp, animation = save
        save_rollout_dir(Path(d), key, r, names, timestamp, animation)
    return r
