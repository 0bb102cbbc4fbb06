"""Self-contained run directories: every file a scene names lives inside the run directory, so a run resumes,
a rollout re-simulates and the directory moves to another machine without the mesh cache it was built from."""

from __future__ import annotations

import json
import pickle
import shutil
from pathlib import Path

import numpy as np
import pytest

from simpact.core.scene import RigidObject, SceneSpec
from simpact.core.types import Pose
from simpact.planning import PlannerConfig, plan
from simpact.planning.rundir import RunDir, rollout_key

from .helpers import carton_scene, observation_of
from .test_rundir import Killed, _backend

CFG = PlannerConfig(k=4, k_max=6, workers=0, record={"width": 160, "height": 120})


def _mesh_scene(cache: Path) -> SceneSpec:
    """The carton scene plus a grey block given as a mesh with two convex parts, its files in ``cache`` (as
    perception's mesh cache holds them) and named relatively, and a wedge named by an absolute path."""
    import trimesh

    (cache / "meshes").mkdir(parents=True)
    trimesh.creation.box((0.04, 0.04, 0.04)).export(cache / "meshes" / "grey_block.obj")
    for i, x in enumerate((-0.01, 0.01)):
        half = trimesh.creation.box((0.02, 0.04, 0.04), transform=trimesh.transformations.translation_matrix((x, 0, 0)))
        half.export(cache / "meshes" / f"grey_block_part{i}.obj")
    wedge = cache / "elsewhere" / "wedge.obj"
    wedge.parent.mkdir()
    trimesh.creation.box((0.03, 0.03, 0.03)).export(wedge)
    base = carton_scene()
    block = RigidObject(
        name="grey_block",
        shape="mesh",
        size_m=(0.04, 0.04, 0.04),
        mesh_file="meshes/grey_block.obj",
        convex_parts=("meshes/grey_block_part0.obj", "meshes/grey_block_part1.obj"),
        pose=Pose(position=(0.45, 0.22, 0.02)),
        mass_kg=0.2,
    )
    other = RigidObject(
        name="wedge",
        shape="mesh",
        size_m=(0.03, 0.03, 0.03),
        mesh_file=str(wedge),
        pose=Pose(position=(0.6, -0.22, 0.015)),
        mass_kg=0.1,
    )
    return base.model_copy(update={"objects": (*base.objects, block, other), "base_dir": str(cache)})


def _named_files(scene_json: Path) -> list[str]:
    data = json.loads(scene_json.read_text())
    return [p for o in data["objects"] for p in ([o["mesh_file"]] if o.get("mesh_file") else []) + o["convex_parts"]]


def test_a_saved_scene_names_only_relative_files_that_lie_beside_it(tmp_path):
    """save_scene copies every mesh and convex part into the run's scene folder, byte for byte, and names them
    by relative paths (an absolute path becomes meshes/<object>__<file>); loading from the run resolves them."""
    scene = _mesh_scene(tmp_path / "cache")
    run = RunDir(tmp_path / "run")
    p = run.save_scene(scene)
    names = _named_files(p)
    assert names == [
        "meshes/grey_block.obj",
        "meshes/grey_block_part0.obj",
        "meshes/grey_block_part1.obj",
        "meshes/wedge__wedge.obj",
    ]
    for n in names:
        assert (p.parent / n).read_bytes() == scene.resolve(
            n if "wedge" not in n else scene.objects[-1].mesh_file
        ).read_bytes()
    shutil.rmtree(tmp_path / "cache")
    loaded = run.load_scene()
    assert loaded is not None and all(loaded.resolve(n).is_file() for n in names)
    assert all(str(loaded.resolve(n)).startswith(str((tmp_path / "run").resolve())) for n in names)


def test_a_scene_that_names_missing_files_is_not_resumed_from(tmp_path):
    """A run directory written before scenes were self-contained (scene.json naming meshes it lacks, the bug of
    issue 15) gives no scene, so the planner perceives again and rewrites it with its files."""
    scene = _mesh_scene(tmp_path / "cache")
    (tmp_path / "run" / "scene").mkdir(parents=True)
    (tmp_path / "run" / "scene" / "scene.json").write_text(scene.model_dump_json())
    assert RunDir(tmp_path / "run").load_scene() is None


@pytest.fixture
def mesh_world(tmp_path):
    scene = _mesh_scene(tmp_path / "cache")
    return scene, observation_of(scene)


def test_a_killed_run_with_meshes_resumes_after_its_mesh_cache_is_gone(mesh_world, tmp_path):
    """Killed at the fourth call, moved to another folder, the cache the scene came from deleted, the run resumes
    from its own directory (no scene given, as `simpact plan` reruns do) and ends as an uninterrupted run does."""
    scene, obs = mesh_world
    ref = plan(obs, vlm=_backend(), config=CFG, scene=scene, run_dir=tmp_path / "ref")
    first = _backend(fail_after=4, exc=Killed())
    with pytest.raises(Killed):
        plan(obs, vlm=first, config=CFG, scene=scene, run_dir=tmp_path / "run")
    assert any((tmp_path / "run" / "rollouts").glob("*/key.txt"))
    shutil.move(tmp_path / "run", tmp_path / "elsewhere")
    shutil.rmtree(tmp_path / "cache")
    second = _backend()
    r = plan(obs, vlm=second, config=CFG, run_dir=tmp_path / "elsewhere")
    assert r.resumed_calls == len(first.requests) and r.resumed_rollouts > 0
    assert r.chosen_index == ref.chosen_index and r.success == ref.success and r.rollouts == ref.rollouts
    assert [w.to_context() for w in r.waypoints] == [w.to_context() for w in ref.waypoints]


def test_a_copied_run_directory_re_simulates_its_rollouts_to_the_same_states(mesh_world, tmp_path):
    """A finished run copied elsewhere, with the original and the mesh cache removed, rebuilds its scene from
    the copy; a rollout's key matches its key.txt and simulating it again gives the recorded final poses."""
    from simpact.sim.factory import make_simulator

    scene, obs = mesh_world
    plan(obs, vlm=_backend(), config=CFG, scene=scene, run_dir=tmp_path / "run")
    shutil.copytree(tmp_path / "run", tmp_path / "moved")
    shutil.rmtree(tmp_path / "run")
    shutil.rmtree(tmp_path / "cache")
    for sj in (tmp_path / "moved").rglob("scene.json"):
        for n in _named_files(sj):
            assert not Path(n).is_absolute() and ".." not in Path(n).parts and (sj.parent / n).is_file()
    moved = RunDir(tmp_path / "moved").load_scene()
    assert moved is not None
    d = tmp_path / "moved" / "rollouts" / "0000"
    recorded = pickle.loads((d / "rollout.pkl").read_bytes())
    record = CFG.record.options([o.name for o in moved.objects])
    assert rollout_key(moved, recorded.waypoints, record) == (d / "key.txt").read_text().strip()
    with make_simulator(moved) as sim:
        again = sim.rollout(sim.initial_state(), list(recorded.waypoints), record)
    for name in ("white_carton", "grey_block", "wedge"):
        np.testing.assert_allclose(
            again.final.objects[name].position_m, recorded.final.objects[name].position_m, atol=1e-9
        )
