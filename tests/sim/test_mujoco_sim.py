import json

import numpy as np
import pytest

from simpact.actions import Descend, Grasp, Lift, Push, action_to_waypoints
from simpact.core import geometry as geo
from simpact.core.scene import DOWNWARD_QUAT_WXYZ, GripperSpec, RigidObject, SceneSpec
from simpact.core.types import Pose, Waypoint
from simpact.sim.context import load_rollout_context, write_rollout_dir
from simpact.sim.mujoco import MujocoSimulator, RigidSimConfig
from simpact.sim.protocol import RecordOptions

NO_SHOTS = RecordOptions(screenshots=False)
G = 9.81


def _hold(scene: SceneSpec, seconds: float) -> list[Waypoint]:
    return [Waypoint(pose=scene.gripper.start, gripper_width_m=scene.gripper.start_width_m, duration_s=seconds)]


def test_a_dropped_box_follows_the_closed_form_of_free_fall():
    """z(t) = z0 - g t^2 / 2 within the first-order integrator's error bound g t dt (about 6 mm over 0.3 s)."""
    scene = SceneSpec(
        objects=(RigidObject(name="box", shape="box", size_m=(0.05,) * 3, pose=Pose(position=(0.5, 0, 0.8))),),
        gripper=GripperSpec(start=Pose(position=(0.3, 0.3, 0.3), quat_wxyz=DOWNWARD_QUAT_WXYZ)),
    )
    sim = MujocoSimulator(scene, RigidSimConfig(initial_settle_s=0.0, settle_s=0.0))
    wps = [Waypoint(pose=scene.gripper.start, gripper_width_m=0.1, duration_s=0.1) for _ in range(3)]
    r = sim.rollout(sim.initial_state(), wps, NO_SHOTS)
    for s in r.snapshots:
        t = s.time_s
        z = s.objects["box"].position_m[2]
        assert z == pytest.approx(0.8 - 0.5 * G * t * t, abs=G * t * scene.timestep_s + 1e-4)
        np.testing.assert_allclose(s.objects["box"].position_m[:2], [0.5, 0.0], atol=1e-9)


def test_a_box_resting_on_the_table_stays_put():
    """Over 2 s a resting box drifts less than 0.5 mm and tilts less than 0.1 degrees."""
    scene = SceneSpec(
        objects=(RigidObject(name="box", shape="box", size_m=(0.06, 0.08, 0.1), pose=Pose(position=(0.5, 0, 0.05))),)
    )
    sim = MujocoSimulator(scene)
    r = sim.rollout(sim.initial_state(), _hold(scene, 2.0), NO_SHOTS)
    p0, p1 = r.initial.objects["box"].position_m, r.final.objects["box"].position_m
    assert np.linalg.norm(p1 - p0) < 5e-4
    assert np.degrees(geo.tilt_angle(r.final.objects["box"].quat_wxyz)) < 0.1


def _push(scene, z):
    acts = [Grasp(width=0.0), Descend(delta_z=0.25 - z), Push(delta_x=0.16), Lift(delta_z=0.1)]
    return action_to_waypoints(acts, scene.gripper.start, scene.gripper.start_width_m)


def test_a_low_push_slides_the_carton_upright_and_a_high_push_topples_it(carton_scene):
    """mu h versus half-width decides: at 3 cm it slides (> 5 cm, tilt < 10 deg); at 17 cm it topples (> 60 deg)."""
    sim = MujocoSimulator(carton_scene)
    s0 = sim.initial_state()
    low = sim.rollout(s0, _push(carton_scene, 0.03), NO_SHOTS).final.objects["carton"]
    high = sim.rollout(s0, _push(carton_scene, 0.17), NO_SHOTS).final.objects["carton"]
    assert np.degrees(geo.tilt_angle(low.quat_wxyz)) < 10
    assert low.position_m[0] - 0.5 > 0.05
    assert np.degrees(geo.tilt_angle(high.quat_wxyz)) > 60


def test_rollouts_are_deterministic_and_restart_from_the_given_state(carton_scene):
    """Two rollouts from the same state give identical snapshots (bitwise)."""
    sim = MujocoSimulator(carton_scene)
    s0 = sim.initial_state()
    a = sim.rollout(s0, _push(carton_scene, 0.05), NO_SHOTS)
    b = sim.rollout(s0, _push(carton_scene, 0.05), NO_SHOTS)
    for sa, sb in zip(a.snapshots, b.snapshots):
        np.testing.assert_array_equal(sa.objects["carton"].position_m, sb.objects["carton"].position_m)


def test_the_gripper_grasps_and_lifts_a_box():
    """Closing on a 4 cm box and lifting 10 cm raises it with the hand (within 1.5 cm of the lift)."""
    box = RigidObject(
        name="box",
        shape="box",
        size_m=(0.04, 0.04, 0.06),
        pose=Pose(position=(0.5, 0, 0.03)),
        mass_kg=0.2,
        friction=0.8,
    )
    scene = SceneSpec(
        objects=(box,), gripper=GripperSpec(start=Pose(position=(0.5, 0, 0.15), quat_wxyz=DOWNWARD_QUAT_WXYZ))
    )
    sim = MujocoSimulator(scene)
    wps = action_to_waypoints([Descend(delta_z=0.11), Grasp(width=0.0), Lift(delta_z=0.1)], scene.gripper.start, 0.1)
    r = sim.rollout(sim.initial_state(), wps, NO_SHOTS)
    z = r.final.objects["box"].position_m[2]
    assert z == pytest.approx(0.03 + 0.1, abs=0.015)
    assert r.final.gripper_width_m == pytest.approx(0.04, abs=0.005)


def test_the_gripper_lifts_a_bowl_by_its_edge():
    """A concave bowl (ring of convex pieces) pinched at its rim is lifted off the table."""
    bowl = RigidObject(
        name="bowl",
        shape="bowl",
        size_m=(0.14, 0.14, 0.06),
        pose=Pose(position=(0.5, 0, 0.03)),
        mass_kg=0.15,
        friction=0.7,
        wall_thickness_m=0.006,
    )
    rim_x = 0.5 + 0.07 - 0.006
    scene = SceneSpec(
        objects=(bowl,), gripper=GripperSpec(start=Pose(position=(rim_x, 0, 0.15), quat_wxyz=geo_down_yaw90()))
    )
    sim = MujocoSimulator(scene)
    wps = action_to_waypoints([Descend(delta_z=0.105), Grasp(width=0.0), Lift(delta_z=0.1)], scene.gripper.start, 0.1)
    r = sim.rollout(sim.initial_state(), wps, NO_SHOTS)
    assert r.final.objects["bowl"].position_m[2] > 0.03 + 0.07


def geo_down_yaw90():
    """Downward TCP turned so the jaws open along world x, across the bowl's wall at +x."""
    return tuple(geo.quat_multiply(geo.yaw_quat(np.pi / 2), np.array(DOWNWARD_QUAT_WXYZ)))


def test_a_bowl_can_hold_an_object_inside_it():
    """The bowl's exact decomposition leaves its inside hollow: a ball dropped in rests below the rim."""
    bowl = RigidObject(
        name="bowl", shape="bowl", size_m=(0.16, 0.16, 0.06), pose=Pose(position=(0.5, 0, 0.03)), mass_kg=0.3
    )
    ball = RigidObject(name="ball", shape="sphere", size_m=(0.03,) * 3, pose=Pose(position=(0.5, 0, 0.1)), mass_kg=0.05)
    scene = SceneSpec(objects=(bowl, ball))
    sim = MujocoSimulator(scene)
    r = sim.rollout(sim.initial_state(), _hold(scene, 1.0), NO_SHOTS)
    assert r.final.objects["ball"].position_m[2] < 0.06 - 0.01


def test_a_divergent_scene_yields_a_failed_rollout_not_an_exception():
    """Interpenetrating heavy boxes at a huge time step blow up; the rollout is marked failed with a reason."""
    objs = tuple(
        RigidObject(
            name=f"b{i}",
            shape="box",
            size_m=(0.1, 0.1, 0.1),
            pose=Pose(position=(0.5, 0, 0.05 + 0.01 * i)),
            mass_kg=0.01,
        )
        for i in range(3)
    )
    scene = SceneSpec(objects=objs, timestep_s=0.01)
    sim = MujocoSimulator(scene, RigidSimConfig(max_object_speed_m_s=1.0))
    r = sim.rollout(sim.initial_state(), _hold(scene, 1.0), NO_SHOTS)
    assert not r.ok
    assert "absurd" in r.failure or "diverged" in r.failure or "left the workspace" in r.failure
    assert np.all(np.isfinite(r.final_state))


def test_contacts_between_named_bodies_are_reported(carton_scene):
    """A push that hits the carton reports gripper|carton contact; a hold does not."""
    sim = MujocoSimulator(carton_scene)
    s0 = sim.initial_state()
    rec = RecordOptions(screenshots=False, contact_pairs=(("gripper", "carton"),))
    assert sim.rollout(s0, _push(carton_scene, 0.05), rec).contacts["gripper|carton"]
    assert not sim.rollout(s0, _hold(carton_scene, 0.5), rec).contacts["gripper|carton"]


def test_rollout_directory_has_the_papers_context_and_one_screenshot_per_action(carton_scene, tmp_path):
    """rollout.json carries timestamp, object_names, waypoints and snapshots with the paper's keys."""
    sim = MujocoSimulator(carton_scene)
    r = sim.rollout(sim.initial_state(), _push(carton_scene, 0.05), RecordOptions(frames_every_s=0.2))
    sim.close()
    write_rollout_dir(r, tmp_path, ["carton"], animation="gif")
    ctx = load_rollout_context(tmp_path)
    assert set(ctx) >= {"timestamp", "object_names", "waypoints", "snapshots"}
    assert set(ctx["waypoints"][0]) == {"position", "orientation", "gripper_width", "duration"}
    snap = ctx["snapshots"][0]
    assert set(snap) == {"waypoint_index", "gripper", "objects", "screenshot"}
    assert set(snap["gripper"]) == {"position", "orientation", "width"}
    assert set(snap["objects"]["carton"]) == {"position", "orientation"}
    assert len(ctx["snapshots"]) == len(ctx["waypoints"]) == 4
    for s in ctx["snapshots"]:
        assert (tmp_path / s["screenshot"]).exists()
    assert (tmp_path / "rollout.gif").exists()
    json.dumps(ctx)
