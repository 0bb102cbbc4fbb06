"""The request context follows the binding format (context_format.md) and the paper's rollout context."""

from __future__ import annotations

import numpy as np
import pytest

from simpact.core.scene import DeformableObject, Material, SceneSpec
from simpact.planning.context import Figures, rollout_entry, scene_context
from simpact.sim.factory import make_simulator
from simpact.sim.protocol import RecordOptions

from .helpers import push


def _rollout(scene, observation):
    from simpact.actions.action2pose import action_to_waypoints
    from simpact.actions.parse import parse_proposals

    prop = parse_proposals({"action_proposals": [push(0.2, 0.1)]}).action_proposals[0]
    wps = action_to_waypoints(prop.action_sequence, observation.gripper, workspace=observation.workspace)
    sim = make_simulator(scene)
    try:
        return prop, sim.rollout(sim.initial_state(), wps, RecordOptions(width=320, height=240))
    finally:
        sim.close()


def test_scene_context_has_the_binding_keys_and_object_frame_sizes(scene, observation):
    """Gripper, workspace, table_z and each rigid object's pose, yaw and full extents, rounded to 4 decimals."""
    ctx = scene_context(scene, observation, roles={"white_carton": "target"})
    assert set(ctx) == {"gripper", "workspace", "table_z", "objects", "object_roles", "camera"}
    np.testing.assert_allclose(ctx["camera"]["T_world_cam"], observation.camera.T, atol=1e-4)
    assert set(ctx["gripper"]) == {
        "position",
        "orientation",
        "yaw",
        "yaw_deg",
        "jaw_axis",
        "jaw_axis_yaw_deg",
        "width",
        "tool",
    }
    assert ctx["workspace"]["x"] == [round(v, 4) for v in scene.workspace.x]
    o = ctx["objects"]["white_carton"]
    spec = scene.object("white_carton")
    assert o["kind"] == "rigid" and o["shape"] == spec.shape
    np.testing.assert_allclose(o["size"], spec.size_m, atol=1e-4)
    np.testing.assert_allclose(o["position"], spec.pose.position, atol=1e-4)
    assert len(o["orientation"]) == 4 and isinstance(o["yaw"], float)
    assert {"yaw_deg", "top_z", "extent_along_jaw_axis"} <= set(o)
    assert ctx["object_roles"] == {"white_carton": "target"}


def test_rope_context_has_an_ordered_centerline_ends_and_free_end():
    """A pd rope of 60 particles gives about 20 ordered centreline points, both ends and the free-end index."""
    xs = np.linspace(0.3, 0.6, 60)
    rope = DeformableObject(
        name="rope", solver="pd", particles_m=tuple((x, 0.0, 0.005) for x in xs), material=Material(model="rope")
    )
    ctx = scene_context(SceneSpec(deformables=(rope,)), free_ends={"rope": 0})
    r = ctx["objects"]["rope"]
    assert r["kind"] == "deformable" and r["solver"] == "pd" and r["material"] == "rope"
    assert 18 <= len(r["centerline"]) <= 22
    assert np.all(np.diff([p[0] for p in r["centerline"]]) > 0)
    assert r["ends"] == [[0.3, 0.0, 0.005], [0.6, 0.0, 0.005]] and r["free_end"] == 0
    np.testing.assert_allclose(r["bbox"]["min"], [0.3, 0.0, 0.005], atol=1e-4)


def test_rollout_entry_matches_the_papers_rollout_context(scene, observation):
    """object_names, waypoints and one snapshot per action with gripper, objects and screenshot name; no wall-clock
    timestamp (it would make every request unique, so no transcript could replay it)."""
    prop, r = _rollout(scene, observation)
    figs = Figures(200)
    e = rollout_entry(3, prop, r, scene, timestamp="20260101_000000", figures=figs)
    assert set(e) == {"index", "proposal", "context", "initial", "verdict", "error"} and e["index"] == 3
    c = e["context"]
    assert "timestamp" not in c and c["object_names"] == ["white_carton"]
    assert [set(w) for w in c["waypoints"]] == [{"position", "orientation", "gripper_width", "duration"}] * 4
    assert [s["waypoint_index"] for s in c["snapshots"]] == [0, 1, 2, 3]
    assert all(set(s["gripper"]) == {"position", "orientation", "width"} for s in c["snapshots"])
    assert [s["screenshot"] for s in c["snapshots"]] == ["fig_0.png", "fig_1.png", "fig_2.png", "fig_3.png"]
    assert set(c["snapshots"][0]["objects"]["white_carton"]) == {"position", "orientation"}
    assert {"ok", "failure", "contacts"} <= set(c) and e["initial"]["waypoint_index"] == -1
    assert figs.names == ["fig_0.png", "fig_1.png", "fig_2.png", "fig_3.png"]
    assert all(max(im.shape[:2]) <= 200 for im in figs.images)
    assert e["proposal"]["action_sequence"][0]["type"] == "GRASP"


def test_figures_number_across_entries_and_final_only_attaches_the_last_screenshot(scene, observation):
    """Two entries share one numbering; final_only names only each rollout's last screenshot."""
    prop, r = _rollout(scene, observation)
    figs = Figures(512)
    a = rollout_entry(0, prop, r, scene, figures=figs, final_only=True)
    b = rollout_entry(1, prop, r, scene, figures=figs, final_only=True)
    assert [s.get("screenshot") for s in a["context"]["snapshots"]] == [None, None, None, "fig_0.png"]
    assert b["context"]["snapshots"][-1]["screenshot"] == "fig_1.png" and len(figs.images) == 2


def _yawed_box_scene(box_yaw_deg: float, gripper_quat=(0.0, 1.0, 0.0, 0.0)) -> SceneSpec:
    from simpact.core import geometry as geo
    from simpact.core.scene import GripperSpec, RigidObject
    from simpact.core.types import Pose

    q = tuple(float(v) for v in geo.yaw_quat(np.radians(box_yaw_deg)))
    box = RigidObject(
        name="cube", shape="box", size_m=(0.04, 0.10, 0.06), pose=Pose(position=(0.5, 0.0, 0.03), quat_wxyz=q)
    )
    return SceneSpec(objects=(box,), gripper=GripperSpec(start=Pose(position=(0.5, 0.0, 0.2), quat_wxyz=gripper_quat)))


def test_the_stated_yaw_arithmetic_turns_the_jaws_across_a_rotated_boxs_x_size():
    """Rotating by (object yaw_deg - jaw_axis_yaw_deg), as the prompt says, and rebuilding the context from the
    waypoint action_to_waypoints computes gives the box's x size (4 cm) along the jaw axis; 90 degrees more, its y
    size (10 cm); before turning, the width along the jaws is the rotated box's projection."""
    from simpact.actions.action2pose import action_to_waypoints
    from simpact.actions.primitives import Rotate
    from simpact.core.types import GripperState

    scene = _yawed_box_scene(30.0)
    ctx = scene_context(scene)
    g, o = ctx["gripper"], ctx["objects"]["cube"]
    assert g["yaw_deg"] == 0.0 and g["jaw_axis_yaw_deg"] == 90.0 and o["yaw_deg"] == 30.0
    np.testing.assert_allclose(g["jaw_axis"], [0.0, 1.0, 0.0], atol=1e-4)
    np.testing.assert_allclose(
        o["extent_along_jaw_axis"], 0.04 * np.sin(np.radians(30)) + 0.10 * np.cos(np.radians(30)), atol=1e-4
    )
    np.testing.assert_allclose(o["top_z"], 0.06, atol=1e-4)
    for extra, size in ((0.0, 0.04), (90.0, 0.10)):
        delta = (o["yaw_deg"] + extra - g["jaw_axis_yaw_deg"] + 90.0) % 180.0 - 90.0
        start = GripperState(pose=scene.gripper.start, width_m=0.08)
        wp = action_to_waypoints([Rotate(delta_yaw=float(np.radians(delta)))], start)[-1]
        turned = scene.model_copy(update={"gripper": scene.gripper.model_copy(update={"start": wp.pose})})
        np.testing.assert_allclose(scene_context(turned)["objects"]["cube"]["extent_along_jaw_axis"], size, atol=1e-4)


def test_top_height_follows_the_orientation_and_a_deformables_extent_its_particles():
    """A box tipped onto its side is as tall as its y size; a cylinder lying down as its diameter; a rope along x
    spans nothing along the default jaw axis (y) and its top is its highest particle."""
    from simpact.core import geometry as geo
    from simpact.core.scene import RigidObject
    from simpact.core.types import Pose

    side = tuple(float(v) for v in geo.rpy_to_quat(np.pi / 2, 0.0, 0.0))
    box = RigidObject(
        name="box", shape="box", size_m=(0.04, 0.10, 0.06), pose=Pose(position=(0.5, 0, 0.05), quat_wxyz=side)
    )
    can = RigidObject(
        name="can", shape="cylinder", size_m=(0.06, 0.06, 0.12), pose=Pose(position=(0.4, 0.2, 0.03), quat_wxyz=side)
    )
    xs = np.linspace(0.3, 0.6, 30)
    rope = DeformableObject(
        name="rope",
        solver="pd",
        particles_m=tuple((x, 0.0, 0.005 + 0.01 * (x > 0.5)) for x in xs),
        material=Material(model="rope"),
    )
    objs = scene_context(SceneSpec(objects=(box, can), deformables=(rope,)))["objects"]
    np.testing.assert_allclose([objs["box"]["top_z"], objs["can"]["top_z"]], [0.10, 0.06], atol=1e-4)
    np.testing.assert_allclose(objs["can"]["extent_along_jaw_axis"], 0.12, atol=1e-4)  # its axis lies along y
    assert objs["rope"]["extent_along_jaw_axis"] == 0.0 and objs["rope"]["top_z"] == 0.015


def test_the_context_gives_the_hands_footprint_from_the_simulated_gripper(scene, observation):
    """The palm is 20 cm along the jaw axis, 6 cm across, its underside 4 cm above the TCP (the Franka-like hand
    the rollouts simulate); the paddle tool's jaws are 8 cm wide."""
    from simpact.planning.context import tool_context

    t = scene_context(scene, observation)["gripper"]["tool"]
    assert t["kind"] == "fingers"
    assert t["palm"] == {"length_along_jaw_axis": 0.2, "width_across_jaw_axis": 0.06, "bottom_above_tcp": 0.04}
    assert t["fingers"] == {"width_across_jaw_axis": 0.02, "thickness_along_jaw_axis": 0.012, "tip_below_tcp": 0.01}
    assert tool_context("paddle")["fingers"]["width_across_jaw_axis"] == 0.08


@pytest.mark.parametrize(
    "yaw_deg,want",
    [(180.0, {"+x": "down", "+y": "right"}), (0.0, {"+x": "up", "+y": "left"}), (90.0, {"+x": "right", "+y": "up"})],
)
def test_image_directions_follow_the_camera_around_the_table(yaw_deg, want):
    """A camera 1 m out along the direction yaw_deg, tilted 45 degrees down onto the table centre: at 180 degrees
    (behind the robot's base, looking forward) +x points up the image; facing the robot, down."""
    from simpact.core.types import CameraIntrinsics
    from simpact.planning.context import image_directions

    a = np.radians(yaw_deg + 180.0)  # where the camera stands, seen from the target
    target = np.array([0.5, 0.0, 0.0])
    eye = target + np.array([np.cos(a), np.sin(a), 1.0])
    f = (target - eye) / np.linalg.norm(target - eye)
    r = np.cross(f, [0.0, 0.0, 1.0])
    r /= np.linalg.norm(r)
    d = np.cross(f, r)  # image down
    T = np.eye(4)
    T[:3, :3] = np.column_stack([r, d, f])
    T[:3, 3] = eye
    K = CameraIntrinsics(fx=600, fy=600, cx=320, cy=240, width=640, height=480)
    assert image_directions(T, K, target) == want
