"""One world per trial process, reset across seeds: a benchmark world's bridge server (a venv, an env, lavapipe's
first frame: 20 s or more for ManiSkill) is built once and ``reset(seed)`` for each later trial of the same task.

A world that can reset (``BridgeWorld.reset``) stays open between trials; one that cannot (the lab's, the example)
is made for its trial and closed after it. A world whose trial raised is closed, so the next trial starts from a
fresh one. The process keeps at most one world: another world, task or options closes the one it holds.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from simpact.bench.spec import TrialSpec
from simpact.core import stop

_HELD: dict[str, Any] = {}  # key -> the open world (at most one)


def _key(spec: TrialSpec) -> str:
    return json.dumps([spec.world, spec.task, spec.world_options], sort_keys=True, default=str)


def _make(spec: TrialSpec) -> Any:
    from simpact.worlds import registry

    return registry.make(f"{spec.world}:{spec.task}", seed=spec.seed, **spec.world_options)


@contextmanager
def trial_world(spec: TrialSpec) -> Iterator[Any]:
    """The trial's world at its seed (in its moved frame when the spec says so): the held one reset, else a new
    one; kept open afterwards if it can reset, closed otherwise and whenever the trial raised."""
    key = _key(spec)
    world = _HELD.pop(key, None)
    if world is not None:
        try:
            world.reset(spec.seed)
        except Exception:  # noqa: BLE001 - a server that died or refuses: a fresh world instead
            _close(world)
            world = None
    if world is None:
        close_held()
        world = _make(spec)
    shown = world
    if spec.move:
        from simpact.worlds.moved import MovedFrame, parse_move

        shown = MovedFrame(world, parse_move(spec.move))
    try:
        yield shown
    except BaseException:
        _close(world)
        raise
    if callable(getattr(world, "reset", None)):
        _HELD[key] = world
    else:
        _close(world)


def _close(world: Any) -> None:
    try:
        world.close()
    except Exception:  # noqa: BLE001 - closing is best effort; a dead server is already gone
        pass


@stop.on_stop
def close_held() -> None:
    """Close the world this process holds (the end of a bench, a stop)."""
    for key in list(_HELD):
        _close(_HELD.pop(key))
