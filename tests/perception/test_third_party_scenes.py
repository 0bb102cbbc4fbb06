"""Scenes that look nothing like the lab: a wood-grain table, objects in bins (whose floor is their support), a red
robot arm in view, objects named by what they are; and saved Meta-World observations (tests/fixtures/metaworld,
their README says how to regenerate them) checked against the benchmark's ground truth."""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path

import numpy as np
import pytest
from synthetic import Prim, render
from third_party_scene import CAN_D_M, CAN_H_M, render_bin_scene

from simpact.core.observation import Observation
from simpact.core.types import GripperState, Pose
from simpact.perception.objects import ObjectQuery
from simpact.perception.pipeline import perceive
from simpact.perception.segment import SegmenterConfig, TabletopSegmenter, find_clusters, fit_table_plane

FIXTURES = Path(__file__).parents[1] / "fixtures" / "metaworld"
TOL_M = 0.005

RED_CAN = ObjectQuery(name="red can", kind="rigid", shape="cylinder")
YELLOW_BLOCK = ObjectQuery(name="yellow block", kind="rigid", shape="box", role="reference")
BINS = (
    ObjectQuery(name="blue bin", kind="rigid", shape="open_box", role="support"),
    ObjectQuery(name="green bin", kind="rigid", shape="open_box", role="support"),
)


@cache
def _bin_scene(noise_seed: int | None = 0):
    return render_bin_scene(noise_seed=noise_seed)


def _object(p, name):
    return next(o for o in p.scene.objects if o.name == name)


def _on_robot(p, scene) -> dict[str, float]:
    """The fraction of each perceived object's mask on the robot's own pixels."""
    return {n: float((m & scene.robot_mask).sum() / max(m.sum(), 1)) for n, m in p.masks.items()}


@pytest.mark.parametrize("noise_seed", [0, None])
def test_a_red_can_in_a_bin_is_found_with_the_arm_in_view(noise_seed):
    """The red can in the blue bin, beside a red arm and pedestal: centre and height within 5 mm, inside the blue
    bin, standing on its floor; no perceived object lies on the robot."""
    s = _bin_scene(noise_seed)
    p = perceive(s.observation, queries=[RED_CAN, YELLOW_BLOCK])
    can, truth = _object(p, "red_can"), s.items["red can"]
    assert np.linalg.norm(np.subtract(can.pose.position, truth["position_m"])) < TOL_M, can.pose.position
    assert abs(can.size_m[2] - CAN_H_M) < TOL_M, can.size_m
    assert abs(can.size_m[0] - CAN_D_M) < TOL_M, can.size_m
    bin_xy, half = np.array(s.bins["blue bin"]["centre_xy_m"]), np.array(s.bins["blue bin"]["outer_m"][:2]) / 2
    assert np.all(np.abs(np.array(can.pose.position[:2]) - bin_xy) < half)
    bottom = can.pose.position[2] - can.size_m[2] / 2
    assert abs(bottom - s.bins["blue bin"]["floor_m"]) < TOL_M, "not extended down to the table"
    assert all(f < 0.02 for f in _on_robot(p, s).values()), _on_robot(p, s)


def test_an_object_in_a_bin_rests_on_that_bin_when_the_bins_are_in_the_scene():
    """With the bins among the objects, each item's support is its own bin, at that bin's floor height."""
    s = _bin_scene()
    p = perceive(s.observation, queries=[RED_CAN, YELLOW_BLOCK, *BINS])
    diag = {d.name: d for d in p.objects}
    assert diag["red_can"].support == "blue_bin"
    assert diag["yellow_block"].support == "green_bin"
    assert abs(diag["red_can"].support_height_m - s.bins["blue bin"]["floor_m"]) < TOL_M
    assert abs(diag["yellow_block"].support_height_m - s.bins["green bin"]["floor_m"]) < TOL_M
    assert diag["blue_bin"].support == "table" and diag["green_bin"].support == "table"
    assert not p.warnings, p.warnings


def test_a_bin_no_query_names_joins_the_scene_under_its_object_and_the_scene_stays_at_rest():
    """Queries for the can and the block only: each one's bin joins the scene as a fixed open box with its floor at
    the measured height, and a rollout with the gripper held still moves neither object more than 3 mm."""
    from simpact.core.types import Waypoint
    from simpact.sim.mujoco import MujocoSimulator

    s = _bin_scene()
    p = perceive(s.observation, queries=[RED_CAN, YELLOW_BLOCK])
    bins = {o.name: o for o in p.scene.objects if o.name.startswith("support_of_")}
    assert set(bins) == {"support_of_red_can", "support_of_yellow_block"} and all(b.fixed for b in bins.values())
    for name, key in (("support_of_red_can", "blue bin"), ("support_of_yellow_block", "green bin")):
        assert abs(bins[name].container.floor_height_m - s.bins[key]["floor_m"]) < TOL_M
        assert np.linalg.norm(np.subtract(bins[name].pose.position[:2], s.bins[key]["centre_xy_m"])) < TOL_M
    g = p.scene.gripper
    with MujocoSimulator(p.scene) as sim:
        r = sim.rollout(sim.initial_state(), [Waypoint(pose=g.start, gripper_width_m=g.start_width_m, duration_s=0.5)])
    assert r.ok, r.failure
    for o in p.scene.objects:
        moved = np.linalg.norm(np.subtract(r.final.objects[o.name].position_m, o.pose.position))
        assert moved < 0.003, (o.name, moved)


def test_a_soda_can_named_without_a_colour_is_found_by_its_shape_and_size():
    """'the soda can' (no colour word, no shape hint) takes the can-sized cylinder, not the block, a bin or the arm."""
    s = _bin_scene()
    p = perceive(s.observation, queries=[ObjectQuery(name="soda can", kind="rigid")])
    can = _object(p, "soda_can")
    assert np.linalg.norm(np.subtract(can.pose.position[:2], s.items["red can"]["position_m"][:2])) < 0.01


def test_a_red_object_that_is_not_there_is_not_given_the_red_arm():
    """A query for a red box, absent from the scene, is left unmatched rather than taking a red arm link."""
    s = _bin_scene()
    seg = TabletopSegmenter()
    got = {
        sg.name
        for sg in seg.segment(
            s.observation, [RED_CAN, ObjectQuery(name="red box", kind="rigid", shape="box", role="reference")]
        )
    }
    assert got == {"red can"}
    assert {c.robot for c in seg.last_scene.robot} >= {"base", "arm"}


def test_no_cluster_kept_as_a_possible_object_lies_on_the_robot():
    """Every cluster left for the queries is off the robot's pixels; the robot's clusters are nearly all robot."""
    s = _bin_scene()
    ts = find_clusters(s.observation, SegmenterConfig())
    mask = s.robot_mask.ravel()
    for c in ts.clusters:
        assert mask[c.pixel_index].mean() < 0.05, (c.index, c.rect_size_m, c.height_m)
    for c in ts.robot:
        assert mask[c.pixel_index].mean() > 0.9, (c.robot, c.rect_size_m, c.height_m)


def test_a_wood_grain_table_gives_no_clusters():
    """An empty wood-grain table with depth noise: nothing above the table but the robot."""
    s = render_bin_scene(bins=(), items=(), noise_seed=1)
    ts = find_clusters(s.observation, SegmenterConfig())
    assert ts.clusters == (), [(c.rect_size_m, c.height_m, c.lab) for c in ts.clusters]


def _with_gripper(obs, position, width=0.08):
    g = GripperState(pose=Pose(position=position, quat_wxyz=(0.0, 1.0, 0.0, 0.0)), width_m=width)
    return type(obs)(rgb=obs.rgb, depth_m=obs.depth_m, camera=obs.camera, instruction=obs.instruction, gripper=g)


def test_a_block_held_between_the_jaws_is_not_the_robot():
    """A block hanging 10 cm above the table between the jaws is an object (the held one), not a floating link."""
    held = Prim("box", (0.04, 0.04, 0.04), (0.5, 0.0), rgb=(0.2, 0.3, 0.8), z_m=0.12)
    obs = _with_gripper(render([held]), (0.5, 0.0, 0.12))
    ts = find_clusters(obs, SegmenterConfig())
    assert len(ts.clusters) == 1 and ts.robot == ()
    hanging = _with_gripper(render([held]), (0.5, 0.3, 0.12))  # the same block, the gripper elsewhere
    assert find_clusters(hanging, SegmenterConfig()).clusters == ()


def test_an_object_whose_foot_is_hidden_behind_a_taller_one_is_kept():
    """A small box behind a tall one (its lower part hidden from the camera) rests on the table: it is kept."""
    tall = Prim("box", (0.04, 0.12, 0.10), (0.42, 0.0), rgb=(0.5, 0.5, 0.5))
    small = Prim("box", (0.05, 0.05, 0.08), (0.5, 0.0), rgb=(0.8, 0.2, 0.2))
    obs = render([tall, small])
    ts = find_clusters(obs, SegmenterConfig())
    red = [c for c in ts.clusters if c.lab[1] > 30]
    assert len(red) == 1 and ts.robot == ()
    assert red[0].base_m > 0.04  # seen only above the tall box: hanging, as far as its visible points go
    assert red[0].support_m == 0.0


def test_the_table_plane_is_not_tilted_by_a_plate_lying_on_clean_depth():
    """Clean depth: a 3 mm plate at one end of the table (within RANSAC's 5 mm; a robot's base plate) does not tilt
    the plane."""
    rng = np.random.default_rng(0)
    xy = rng.uniform(0.0, 1.0, (40000, 2))
    z = np.where(xy[:, 0] < 0.08, 0.003, 0.0)
    plane, _ = fit_table_plane(np.column_stack([xy, z]))
    assert plane.tilt_deg < 1e-3
    np.testing.assert_allclose(plane.offset_m, 0.0, atol=1e-5)
    noisy, _ = fit_table_plane(np.column_stack([xy, z + rng.normal(0, 0.0025, len(z))]))
    assert noisy.residual_m > 0.002  # a noisy table keeps RANSAC's threshold


# --- Meta-World ----------------------------------------------------------------------------------------------
PUCK = ObjectQuery(name="red puck", kind="rigid", shape="cylinder")
MW_QUERIES = {
    "push_1": [PUCK],
    "push-wall_1_near": [PUCK, ObjectQuery(name="grey wall", kind="rigid", shape="box", role="obstacle")],
    "sweep-into_1": [ObjectQuery(name="grey block", kind="rigid", shape="box")],
}


@cache
def _metaworld(name: str, given: bool):
    d = FIXTURES / name
    obs = Observation.load(d)
    return perceive(obs, queries=MW_QUERIES[name] if given else None), json.loads((d / "ground_truth.json").read_text())


def _errors(p, truth) -> list[tuple[str, float, float]]:
    """(true name, position error, largest size error) of each true object against its nearest perceived one (world
    frame; footprint sides compared sorted, since the table frame turns x and y)."""
    out = []
    for g in truth:
        pos = {o.name: p.frame.point_to_world(np.array(o.pose.position)) for o in p.scene.objects}
        name = min(pos, key=lambda n: np.linalg.norm(pos[n] - g["position_m"]))
        o = next(o for o in p.scene.objects if o.name == name)
        size = np.r_[np.sort(o.size_m[:2]), o.size_m[2]] - np.r_[np.sort(g["size_m"][:2]), g["size_m"][2]]
        out.append((g["name"], float(np.linalg.norm(pos[name] - g["position_m"])), float(np.abs(size).max())))
    return out


@pytest.mark.parametrize("name", sorted(MW_QUERIES))
def test_metaworld_task_objects_are_found_within_5_mm_and_the_arm_is_never_one(name):
    """Each true object within 5 mm (centre) and 5 mm (every side), and nothing else in the scene: the red arm, its
    pedestal and the table's rims are not objects."""
    p, truth = _metaworld(name, True)
    assert len(p.scene.objects) == len(truth), [o.name for o in p.scene.objects]
    for true_name, pos, size in _errors(p, truth):
        assert pos <= TOL_M and size <= TOL_M, (name, true_name, pos, size)


@pytest.mark.parametrize("name", sorted(MW_QUERIES))
def test_metaworld_with_the_offline_object_list_returns_no_robot_part(name):
    """With the offline Q1's objects (which add a 'puck' reference in push-wall), every perceived object is a true
    one: a query with no match is left out rather than given an arm link."""
    p, truth = _metaworld(name, False)
    for o in p.scene.objects:
        w = p.frame.point_to_world(np.array(o.pose.position))
        assert min(np.linalg.norm(w - g["position_m"]) for g in truth) < 0.01, (o.name, w)


def test_a_two_coloured_peg_is_one_object_within_5_mm_of_maniskills_truth():
    """ManiSkill's LiftPegUpright peg is half red, half blue: the colour-coherent clusters split it in two, and the
    query "red and blue peg" takes both halves (before, it took one half and missed the peg's centre by 6 cm)."""
    d = Path(__file__).parents[1] / "fixtures" / "maniskill" / "lift_peg_upright_5"
    obs = Observation.load(d)
    truth = json.loads((d / "ground_truth.json").read_text())[0]
    ps = perceive(obs)  # Q1 from the default backend, which reads the instruction
    (peg,) = ps.scene.objects
    pose = ps.frame.pose_to_world(peg.pose)
    assert np.linalg.norm(np.asarray(pose.position) - truth["position_m"]) < 0.005
    assert abs(max(peg.size_m) - max(truth["size_m"])) < 0.005
