"""The bench's world cache: one world per process, reset across seeds of a task, replaced for another task."""

from __future__ import annotations

import pytest

from simpact.bench import worlds
from simpact.bench.spec import BenchConfig, parse_methods


class FakeWorld:
    def __init__(self, task, seed, resettable=True):
        self.task, self.seeds, self.closed = task, [seed], False
        if not resettable:
            self.reset = None  # type: ignore[assignment]

    def reset(self, seed):  # noqa: F811 - replaced by None on a world that cannot reset
        self.seeds.append(seed)

    def close(self):
        self.closed = True


def _specs(tasks, seeds):
    return BenchConfig(
        world="maniskill", tasks=tuple(tasks), methods=parse_methods("simpact"), seeds=seeds
    ).trial_specs()


@pytest.fixture
def made(monkeypatch):
    out = []

    def make(spec):
        out.append(FakeWorld(spec.task, spec.seed, resettable=spec.task != "once"))
        return out[-1]

    monkeypatch.setattr(worlds, "_make", make)
    yield out
    worlds.close_held()


def test_one_world_is_reset_across_the_seeds_of_a_task_and_replaced_for_another(made):
    """Three seeds of one task build one world and reset it twice; the next task closes it and builds its own."""
    for spec in _specs(["PushCube-v1", "PickCube-v1"], (100, 101, 102)):
        with worlds.trial_world(spec) as w:
            assert w.task == spec.task and w.seeds[-1] == spec.seed
    assert [w.task for w in made] == ["PushCube-v1", "PickCube-v1"]
    assert made[0].seeds == [100, 101, 102] and made[0].closed
    assert not made[1].closed
    worlds.close_held()
    assert made[1].closed


def test_a_world_that_cannot_reset_or_whose_trial_raised_is_closed(made):
    """A world without reset lives for its trial only; one whose trial raised is not handed to the next trial."""
    for spec in _specs(["once"], (100, 101)):
        with worlds.trial_world(spec):
            pass
    assert len(made) == 2 and all(w.closed for w in made)
    spec = _specs(["PushCube-v1"], (100,))[0]
    with pytest.raises(RuntimeError), worlds.trial_world(spec):
        raise RuntimeError("boom")
    assert made[-1].closed
    with worlds.trial_world(spec) as w:
        assert w is not made[2]
