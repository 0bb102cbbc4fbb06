"""After an action: an object held between the jaws is told from the fingers by the gripper's known geometry at its
proprioceptive pose, and a stacked object from its support by the sizes perceived before the action, so that each
comes back its own size. Scenes are MuJoCo renders of the third-party bin scene's table, arm and hand."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
from third_party_scene import Item, render_bin_scene

from simpact.core.types import CameraIntrinsics, CameraSpec
from simpact.perception.objects import ObjectQuery
from simpact.perception.pipeline import perceive
from simpact.perception.remembered import KnownObject, fit_known_footprint, grow_to_known, known_objects
from simpact.perception.segment import SegmenterConfig, find_clusters, robot_points
from simpact.perception.segment.held import holds_something
from simpact.sim import gripper_geometry as gg

CUBE_M = 0.04
TOL_M = 0.005
TCP_M = (0.36, 0.0, 0.15)  # lifted: the held cube's bottom is 13 cm above the table
PARKED_M = (0.30, 0.0, 0.35)  # the hand out of the way above the table
BLUE_CUBE = ObjectQuery(name="blue cube", kind="rigid", shape="box")
RED_CUBE = ObjectQuery(name="red cube", kind="rigid", shape="box")
GREEN_CUBE = ObjectQuery(name="green cube", kind="rigid", shape="box", role="support")
RED_BLOCK = ObjectQuery(name="red block", kind="rigid", shape="box", role="support")


def side_camera() -> CameraSpec:
    """Low, from the side the jaws open to: the held cube shows a side free of the jaws and, beside and below the
    jaw in front of it, the side it is pinched by (the palm hides its top from any camera above it)."""
    K = CameraIntrinsics(fx=605.0, fy=605.0, cx=320, cy=240, width=640, height=480)
    return CameraSpec.look_at(eye=(0.61, -0.54, 0.37), target=(0.36, 0.0, 0.08), intrinsics=K)


def _cube(name: str, xy, rgb, z_m: float | None = None) -> Item:
    return Item(name, "box", (CUBE_M,) * 3, tuple(xy), rgb, z_m=z_m)


@cache
def _held(noise_seed: int | None, width_m: float = CUBE_M):
    cube = _cube("blue cube", TCP_M[:2], (0.15, 0.3, 0.85), z_m=TCP_M[2])
    return render_bin_scene(
        bins=(), items=(cube,), tcp_m=TCP_M, width_m=width_m, noise_seed=noise_seed, camera=side_camera()
    )


def _object(p, name):
    return next(o for o in p.scene.objects if o.name == name)


@pytest.mark.parametrize("noise_seed", [0, None])
def test_a_cube_held_between_the_jaws_and_lifted_is_its_own_size(noise_seed):
    """A 4 cm cube held by jaws 4 cm apart, 13 cm above the table: each side within 5 mm of 4 cm, its bottom its
    own lowest point (not the table), resting on the gripper."""
    s = _held(noise_seed)
    p = perceive(s.observation, queries=[BLUE_CUBE])
    cube, diag = _object(p, "blue_cube"), p.objects[0]
    np.testing.assert_allclose(cube.size_m, [CUBE_M] * 3, atol=TOL_M)
    bottom = cube.pose.position[2] - cube.size_m[2] / 2
    assert abs(bottom - (TCP_M[2] - CUBE_M / 2)) < TOL_M, bottom
    assert diag.support == "gripper" and not p.warnings, (diag, p.warnings)


def test_a_held_cube_half_hidden_by_a_finger_grows_to_its_size_before_the_lift():
    """From the tripod camera the jaw in front hides the held cube's far half: seen alone it is fitted under 2.5 cm
    deep; with its size perceived on the table before the grasp it grows away from the camera to within 5 mm of 4 cm
    on every side, its centre within 5 mm of the TCP."""
    cube = _cube("blue cube", TCP_M[:2], (0.15, 0.3, 0.85))
    before = render_bin_scene(bins=(), items=(cube,), tcp_m=PARKED_M, width_m=0.08, noise_seed=0)
    p0 = perceive(before.observation, queries=[BLUE_CUBE])
    lifted = _cube("blue cube", TCP_M[:2], (0.15, 0.3, 0.85), z_m=TCP_M[2])
    s = render_bin_scene(bins=(), items=(lifted,), tcp_m=TCP_M, width_m=CUBE_M, noise_seed=0)
    alone = perceive(s.observation, queries=[BLUE_CUBE], frame=p0.frame)
    assert min(_object(alone, "blue_cube").size_m[:2]) < 0.025, _object(alone, "blue_cube").size_m
    p = perceive(s.observation, queries=[BLUE_CUBE], frame=p0.frame, known=known_objects(p0.scene))
    held = _object(p, "blue_cube")
    np.testing.assert_allclose(held.size_m, [CUBE_M] * 3, atol=TOL_M)
    np.testing.assert_allclose(held.pose.position, TCP_M, atol=TOL_M)
    assert p.objects[0].support == "gripper"


def test_a_box_fit_short_of_its_remembered_side_grows_away_from_the_camera():
    """A 4 x 2.5 x 4 cm box fit, remembered 4 x 4 cm: its short side grows by 1.5 cm, its centre moving 7.5 mm
    away from the camera; a side within the tolerance and a cylinder are left as they are."""
    from simpact.perception.reconstruct import OrientedBox, RigidFit

    T = np.eye(4)
    T[:3, 3] = (0.5, 0.0, 0.02)
    box = OrientedBox(T[:3, 3].copy(), np.array([0.04, 0.025, 0.04]), 0.0)
    fit = RigidFit("box", np.array([0.04, 0.025, 0.04]), T, box, 0.0)
    known = KnownObject(
        name="box", shape="box", height_m=0.04, footprint_m=(0.04, 0.04), position_m=(0.5, 0.0, 0.02), rgb=(1, 0, 0)
    )
    grown = grow_to_known(fit, known, np.array([0.5, -0.6, 0.5]))  # the camera on the -y side
    np.testing.assert_allclose(grown.size_m, [0.04, 0.04, 0.04], atol=1e-9)
    np.testing.assert_allclose(grown.T_world_obj[:3, 3], [0.5, 0.0075, 0.02], atol=1e-9)
    near = KnownObject(**{**known.model_dump(), "footprint_m": (0.04, 0.028)})
    assert grow_to_known(fit, near, np.array([0.5, -0.6, 0.5])) is fit
    cyl = RigidFit("cylinder", fit.size_m, T, box, 0.0)
    assert grow_to_known(cyl, known, np.array([0.5, -0.6, 0.5])) is cyl


def test_the_held_cubes_points_lie_between_the_jaws_and_none_inside_a_finger():
    """The self-filter spares what lies between the jaws' inner faces when something is held: the held cube's
    points reach both inner faces, and none lies inside a finger's box."""
    s = _held(None)
    obs = s.observation
    ts = find_clusters(obs, SegmenterConfig())
    (c,) = ts.clusters
    fingers = gg.finger_boxes(obs.gripper.pose.position, obs.gripper.pose.quat_wxyz, obs.gripper.width_m)
    for b in fingers:
        local = (c.points_world - b.center_m) @ b.R_world_box
        assert not np.any(np.all(np.abs(local) < b.half_extents_m, axis=1))
    y = (c.points_world - np.asarray(TCP_M)) @ np.array([0.0, 1.0, 0.0])
    assert y.min() < -CUBE_M / 2 + 0.002 and y.max() > CUBE_M / 2 - 0.002, (y.min(), y.max())
    assert c.support_m == pytest.approx(c.base_m)  # it rests on nothing


def test_an_empty_gripper_keeps_the_self_filters_margin_around_its_jaws():
    """With nothing between the jaws the gripper holds nothing, and the filter is the boxes grown by the margin."""
    s = render_bin_scene(bins=(), items=(), tcp_m=TCP_M, width_m=0.06, noise_seed=0, camera=side_camera())
    P = s.observation.points_world().reshape(-1, 3)
    P = P[np.isfinite(P[:, 2])]
    assert not holds_something(P, s.observation.gripper)
    assert find_clusters(s.observation, SegmenterConfig()).clusters == ()
    hit = robot_points(P, s.observation.gripper, 0.01)
    assert hit.sum() > 500  # the margin took the jaws' noisy surfaces


def test_a_cube_between_open_jaws_on_the_table_still_stands_on_the_table():
    """Open jaws lowered around a cube resting on the table (a grasp about to close): it is not held, and stands on
    the table at its full height."""
    cube = _cube("blue cube", TCP_M[:2], (0.15, 0.3, 0.85))
    s = render_bin_scene(
        bins=(), items=(cube,), tcp_m=(*TCP_M[:2], 0.03), width_m=0.08, noise_seed=0, camera=side_camera()
    )
    p = perceive(s.observation, queries=[BLUE_CUBE])
    cube_p = _object(p, "blue_cube")
    assert p.objects[0].support == "table"
    assert abs(cube_p.size_m[2] - CUBE_M) < TOL_M and abs(cube_p.pose.position[2] - CUBE_M / 2) < TOL_M


# --- stacks ---------------------------------------------------------------------------------------------------
LOWER_XY, UPPER_FROM_XY = (0.42, -0.05), (0.45, 0.12)


def _stack_scenes(upper_rgb, lower_rgb, noise_seed):
    """The two cubes side by side on the table, then the upper one stacked on the lower (which did not move)."""
    before = render_bin_scene(
        bins=(),
        items=(_cube("upper", UPPER_FROM_XY, upper_rgb), _cube("lower", LOWER_XY, lower_rgb)),
        tcp_m=PARKED_M,
        width_m=0.08,
        noise_seed=noise_seed,
    )
    after = render_bin_scene(
        bins=(),
        items=(_cube("upper", LOWER_XY, upper_rgb, z_m=1.5 * CUBE_M), _cube("lower", LOWER_XY, lower_rgb)),
        tcp_m=PARKED_M,
        width_m=0.08,
        noise_seed=noise_seed,
    )
    return before, after


def _after_stack(upper_rgb, lower_rgb, queries, noise_seed, remember=True):
    before, after = _stack_scenes(upper_rgb, lower_rgb, noise_seed)
    p0 = perceive(before.observation, queries=queries)
    names = {
        o.name: ("upper" if np.linalg.norm(np.subtract(o.pose.position[:2], UPPER_FROM_XY)) < 0.02 else "lower")
        for o in p0.scene.objects
    }
    assert sorted(names.values()) == ["lower", "upper"], names
    p1 = perceive(
        after.observation, queries=queries, frame=p0.frame, known=known_objects(p0.scene) if remember else None
    )
    return p1, {v: k for k, v in names.items()}


def _check_stack(p, role):
    diag = {d.name: d for d in p.objects}
    upper, lower = _object(p, role["upper"]), _object(p, role["lower"])
    np.testing.assert_allclose(upper.size_m, [CUBE_M] * 3, atol=TOL_M, err_msg="upper")
    np.testing.assert_allclose(lower.size_m, [CUBE_M] * 3, atol=TOL_M, err_msg="lower")
    assert np.linalg.norm(np.subtract(lower.pose.position, (*LOWER_XY, CUBE_M / 2))) < TOL_M, lower.pose.position
    assert np.linalg.norm(np.subtract(upper.pose.position, (*LOWER_XY, 1.5 * CUBE_M))) < TOL_M, upper.pose.position
    assert diag[role["upper"]].support == role["lower"], diag[role["upper"]]
    assert abs(diag[role["upper"]].support_height_m - CUBE_M) < TOL_M
    assert diag[role["lower"]].support == "table"
    assert {o.name for o in p.scene.objects} == set(role.values()), "no support object added"


@pytest.mark.parametrize("noise_seed", [0, None])
def test_a_red_cube_stacked_on_a_green_one_keeps_each_cubes_size(noise_seed):
    """Red on green: each cube within 5 mm of 4 cm and of its place, the red one resting on the green one at 4 cm."""
    p, role = _after_stack((0.8, 0.1, 0.1), (0.15, 0.6, 0.2), [RED_CUBE, GREEN_CUBE], noise_seed)
    assert role == {"upper": "red_cube", "lower": "green_cube"}
    _check_stack(p, role)


@pytest.mark.parametrize("noise_seed", [0, None])
def test_two_cubes_of_one_colour_stacked_are_split_where_the_lower_one_ends(noise_seed):
    """Two red cubes, one stacked on the other, seen as one red column 8 cm tall: split at the lower one's 4 cm
    (the lower one is the one that stayed where it was), each its own size, the upper resting on the lower."""
    p, role = _after_stack((0.8, 0.1, 0.1), (0.8, 0.1, 0.1), [RED_CUBE, RED_BLOCK], noise_seed)
    _check_stack(p, role)


def test_without_the_sizes_before_the_stack_the_upper_cube_reaches_down_to_the_table():
    """The same red-on-green stack perceived without memory: the red cube is fitted 8 cm tall from the table (what
    the remembered sizes correct), so the tests above test the memory."""
    p, role = _after_stack((0.8, 0.1, 0.1), (0.15, 0.6, 0.2), [RED_CUBE, GREEN_CUBE], 0, remember=False)
    assert _object(p, role["upper"]).size_m[2] > 1.5 * CUBE_M


def test_a_box_seen_as_two_sides_takes_the_rectangle_of_its_remembered_footprint():
    """Two 4 cm sides of a box (an L) have two smallest rectangles, the true square and a 5.7 x 2.8 cm diagonal one;
    the remembered 4 x 4 cm footprint picks the square."""
    from simpact.perception.reconstruct import PrimitiveReconstructor
    from simpact.perception.segment import Plane

    t = np.linspace(-0.02, 0.02, 41)
    z = np.linspace(0.0, 0.04, 9)
    a = np.array([(x, -0.02, h) for x in t for h in z])  # the side along x
    b = np.array([(0.02, y, h) for y in t for h in z])  # the side along y
    yaw = np.radians(60.0)  # a yaw at which the minimum-area rectangle takes the diagonal one
    R = np.array([[np.cos(yaw), -np.sin(yaw), 0.0], [np.sin(yaw), np.cos(yaw), 0.0], [0.0, 0.0, 1.0]])
    P = np.vstack([a, b]) @ R.T + np.array([0.5, 0.1, 0.0])
    plane = Plane(np.array([0.0, 0.0, 1.0]), 0.0, 1.0)
    fit = PrimitiveReconstructor(icp=False).reconstruct(P, "box", plane, np.array([1.0, -0.5, 0.6]))
    np.testing.assert_allclose(fit.size_m[:2], [0.04 * np.sqrt(2), 0.02 * np.sqrt(2)], atol=1e-3)
    known = KnownObject(
        name="box", shape="box", height_m=0.04, footprint_m=(0.04, 0.04), position_m=(0.5, 0.1, 0.02), rgb=(1, 0, 0)
    )
    again = fit_known_footprint(fit, P, known)
    np.testing.assert_allclose(again.size_m, [0.04, 0.04, 0.04], atol=1e-3)
    np.testing.assert_allclose(again.T_world_obj[:2, 3], [0.5, 0.1], atol=1e-3)
