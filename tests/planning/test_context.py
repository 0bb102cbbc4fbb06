"""The request context follows the binding format (context_format.md) and the paper's rollout context."""

from __future__ import annotations

import numpy as np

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
    assert set(ctx["gripper"]) == {"position", "orientation", "width"}
    assert ctx["workspace"]["x"] == [round(v, 4) for v in scene.workspace.x]
    o = ctx["objects"]["white_carton"]
    spec = scene.object("white_carton")
    assert o["kind"] == "rigid" and o["shape"] == spec.shape
    np.testing.assert_allclose(o["size"], spec.size_m, atol=1e-4)
    np.testing.assert_allclose(o["position"], spec.pose.position, atol=1e-4)
    assert len(o["orientation"]) == 4 and isinstance(o["yaw"], float)
    assert ctx["object_roles"] == {"white_carton": "target"}


def test_rope_context_has_an_ordered_centerline_ends_and_free_end():
    """A pd rope of 60 particles gives about 20 ordered centreline points, both ends and the free-end index."""
    xs = np.linspace(0.3, 0.6, 60)
    rope = DeformableObject(name="rope", solver="pd", particles_m=tuple((x, 0.0, 0.005) for x in xs),
                            material=Material(model="rope"))
    ctx = scene_context(SceneSpec(deformables=(rope,)), free_ends={"rope": 0})
    r = ctx["objects"]["rope"]
    assert r["kind"] == "deformable" and r["solver"] == "pd" and r["material"] == "rope"
    assert 18 <= len(r["centerline"]) <= 22
    assert np.all(np.diff([p[0] for p in r["centerline"]]) > 0)
    assert r["ends"] == [[0.3, 0.0, 0.005], [0.6, 0.0, 0.005]] and r["free_end"] == 0
    np.testing.assert_allclose(r["bbox"]["min"], [0.3, 0.0, 0.005], atol=1e-4)


def test_rollout_entry_matches_the_papers_rollout_context(scene, observation):
    """timestamp, object_names, waypoints and one snapshot per action with gripper, objects and screenshot name."""
    prop, r = _rollout(scene, observation)
    figs = Figures(200)
    e = rollout_entry(3, prop, r, scene, timestamp="20260101_000000", figures=figs)
    assert set(e) == {"index", "proposal", "context", "initial", "verdict", "error"} and e["index"] == 3
    c = e["context"]
    assert c["timestamp"] == "20260101_000000" and c["object_names"] == ["white_carton"]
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
