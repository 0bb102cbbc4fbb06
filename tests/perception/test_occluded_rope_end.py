"""A rope whose free end runs out of sight behind the hovering gripper is reported so, not taken for its end.

Lab development seeds only: on shape_rope seed 51 the gripper at its start pose hides the rope's last 8 cm (the
ground truth says the rope is 8 cm longer than seen); on seed 2 the whole rope is in view.
"""

from functools import cache

import numpy as np
import pytest

from simpact.core.observation import Observation
from simpact.core.types import CameraIntrinsics, CameraSpec, GripperState, Pose
from simpact.lab import make
from simpact.perception.occlusion import hidden_run
from simpact.perception.pipeline import perceive
from simpact.planning.context import perceived_labels, scene_context


@cache
def _perceived(seed: int):
    with make("shape_rope", seed) as world:
        obs = world.observe()
        true_length = float(np.linalg.norm(np.diff(world.deformable_points()["rope"], axis=0), axis=1).sum())
    return perceive(obs), obs, true_length


def _length(P) -> float:
    return float(np.linalg.norm(np.diff(np.asarray(P), axis=0), axis=1).sum())


def test_a_free_end_hidden_by_the_gripper_is_reported_out_of_sight_with_a_warning_and_in_the_context():
    p, obs, true_length = _perceived(51)
    rope = p.scene.deformables[0]
    assert true_length - _length(rope.points) > 0.05  # the premise: part of the rope is hidden
    assert p.rope_hidden_end_m[rope.name] > 0.05
    assert any("runs out of sight" in w and "clear of the camera" in w for w in p.warnings)
    labels = perceived_labels(p)
    ctx = scene_context(
        p.scene, p.observation, roles=labels["roles"], free_ends=labels["free_ends"], hidden_ends=labels["hidden_ends"]
    )
    assert ctx["objects"][rope.name]["free_end_out_of_sight"]["hidden_table_beyond_m"] == p.rope_hidden_end_m[rope.name]


def test_a_rope_seen_whole_has_no_hidden_end_and_its_context_is_unchanged():
    p, obs, true_length = _perceived(2)
    rope = p.scene.deformables[0]
    assert abs(true_length - _length(rope.points)) < 0.02
    assert p.rope_hidden_end_m == {} and "hidden_ends" not in perceived_labels(p)
    assert not any("out of sight" in w for w in p.warnings)


def _flat_observation(occluder_cols: slice | None) -> Observation:
    """A camera 1 m above a table at z = 0 looking straight down; ``occluder_cols`` are image columns where
    something 30 cm above the table hides it."""
    K = CameraIntrinsics.from_fovy(60.0, 160, 120)
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # camera z down, x along world x
    T[2, 3] = 1.0
    depth = np.ones((120, 160), np.float32)
    if occluder_cols is not None:
        depth[:, occluder_cols] = 0.7
    return Observation(
        rgb=np.zeros((120, 160, 3), np.uint8),
        depth_m=depth,
        camera=CameraSpec.from_matrix(K, T),
        instruction="x",
        gripper=GripperState(pose=Pose(), width_m=0.0),
    )


@pytest.mark.parametrize(("cols", "hidden"), [(None, False), (slice(87, 110), True), (slice(120, 150), False)])
def test_a_hidden_run_starts_only_right_at_the_end_and_measures_the_covered_table(cols, hidden):
    """Walking along +x from x = 0.05: a cover from 1.7 cm further on is found and measured; one 33 cm away
    belongs to something else; a bare table hides nothing."""
    obs = _flat_observation(cols)
    K = obs.camera.intrinsics
    run = hidden_run(np.array([0.05, 0.0, 0.005]), np.array([1.0, 0.0]), obs, reach_m=0.4)
    assert run.hidden is hidden
    if hidden:
        # columns 87-109 cover x = (87 - cx) / fx to (110 - cx) / fx on the table (1 m from the camera)
        x0, x1 = (87 - K.cx) / K.fx, (110 - K.cx) / K.fx
        assert run.length_m == pytest.approx(x1 - x0, abs=0.01)
        assert run.starts_after_m == pytest.approx(x0 - 0.05, abs=0.006)


def test_with_the_hand_out_of_view_a_crumb_of_the_rope_does_not_decide_which_end_is_free():
    """Development seed 30 with the hand raised clear of the view: a 5-point crumb (a shaded bit of the rope) near
    the free end made it look as close to "another object" as the held end is to its clamp, and the clamped end was
    taken for the free one. A crumb under a segment's 20 pixels is no object."""
    with make("shape_rope", 30) as world:
        world.park_hand()
        assert world.gripper_state().pose.position[2] > 0.45  # parked high, out of the view
        obs = world.observe()
        rope = world.deformable_points()["rope"]
        clamp = np.asarray(world.object_pose("clamp").position)[:2]
    free = max((rope[0], rope[-1]), key=lambda e: float(np.linalg.norm(e[:2] - clamp)))
    p = perceive(obs)
    perceived_free = np.asarray(p.rope_free_end[p.scene.deformables[0].name])
    assert np.linalg.norm(perceived_free[:2] - free[:2]) < 0.05
