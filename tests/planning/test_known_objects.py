"""The memory of a run keeps each rigid object as first perceived (its size and colour) with where it stood before
the latest action, and a run directory keeps them so that a resumed run perceives its outcome with them too."""

from __future__ import annotations

import json

import pytest

from simpact.core.types import Pose
from simpact.planning import PlannerConfig, plan
from simpact.planning.memory import PerceptionMemory

from .test_rundir import _backend

CFG = PlannerConfig(k=2, k_max=3, workers=0, record={"width": 160, "height": 120})


def _moved(scene, name: str, dx: float, scale: float = 1.0):
    objs = []
    for o in scene.objects:
        if o.name == name:
            p = (o.pose.position[0] + dx, *o.pose.position[1:])
            o = o.model_copy(update={"pose": Pose(position=p, quat_wxyz=o.pose.quat_wxyz)})
            o = o.model_copy(update={"size_m": tuple(scale * v for v in o.size_m)})
        objs.append(o)
    return scene.model_copy(update={"objects": tuple(objs)})


def test_the_memory_keeps_each_objects_first_size_and_its_latest_position(scene):
    """A later scene (perceived after an action) moves an object and sees it bigger: the size stays the first one,
    the position is the latest one."""
    mem = PerceptionMemory()
    mem.remember_objects(scene)
    name = scene.objects[0].name
    first = mem.known_objects()[name]
    assert first.height_m == pytest.approx(scene.objects[0].size_m[2])
    mem.remember_objects(_moved(scene, name, 0.1, scale=1.5))
    now = mem.known_objects()[name]
    assert now.height_m == first.height_m and now.footprint_m == first.footprint_m
    assert now.position_m[0] == pytest.approx(first.position_m[0] + 0.1)


def test_saved_objects_load_back_and_a_broken_entry_is_left_out(scene, tmp_path):
    """save_objects / load_objects round-trip; an entry that does not validate is skipped, a missing file adds none."""
    mem = PerceptionMemory()
    mem.remember_objects(scene)
    path = tmp_path / "known_objects.json"
    mem.save_objects(path)
    data = json.loads(path.read_text())
    data["broken"] = {"name": "broken"}
    path.write_text(json.dumps(data))
    back = PerceptionMemory()
    back.load_objects(path)
    back.load_objects(tmp_path / "missing.json")
    assert back.known_objects() == mem.known_objects()


def test_a_run_directory_keeps_the_objects_and_a_resumed_run_reads_them_back(scene, observation, tmp_path):
    """plan() writes scene/known_objects.json; a fresh memory given to the resumed run holds the same objects."""
    mem = PerceptionMemory()
    plan(observation, vlm=_backend(), config=CFG, scene=scene, run_dir=tmp_path, memory=mem)
    assert (tmp_path / "scene" / "known_objects.json").is_file()
    assert set(mem.known_objects()) == {o.name for o in scene.objects}
    resumed = PerceptionMemory()
    plan(observation, vlm=_backend(), config=CFG, run_dir=tmp_path, memory=resumed)
    assert resumed.known_objects() == mem.known_objects()
