"""Any z-up world frame works: the lab seen in a moved frame gives the same objects, the same plan (moved) and the
same outcome; a slightly tilted table still gives a usable scene; frames that disagree are refused by name."""

from __future__ import annotations

import numpy as np
import pytest

from simpact.core.frames import TableFrame
from simpact.core.types import GripperState, Pose, WorkspaceLimits
from simpact.errors import ObservationError
from simpact.lab import make
from simpact.perception.frame import estimate_table_frame
from simpact.perception.pipeline import perceive
from simpact.worlds.moved import MovedFrame, frame_move

MOVES = {"translated": frame_move(0.3, -0.2, 0.8), "rotated": frame_move(0.3, -0.2, 0.8, 90.0)}
RIGID = ("non_toppling_push", "bowl_stacking", "pivoting", "avoid_obstacle")
DEFORMABLE = ("shape_rope", "shape_dough", "sweeping")


def _positions(perceived) -> dict[str, np.ndarray]:
    out = {o.name: np.asarray(o.pose.position) for o in perceived.scene.objects}
    out.update({d.name: d.points.mean(axis=0) for d in perceived.scene.deformables})
    return out


def test_a_table_frame_round_trips_points_poses_and_an_axis_aligned_workspace_rotated_by_ninety_degrees():
    """to_world(to_table(p)) = p; a workspace rotated by 90 degrees about z stays the same box, exactly."""
    f = TableFrame(np.linalg.inv(frame_move(0.3, -0.2, 0.8, 90.0)))
    p = np.array([[0.5, 0.1, 0.2], [0.2, -0.3, 0.05]])
    np.testing.assert_allclose(f.point_to_world(f.point_to_table(p)), p, atol=1e-12)
    pose = Pose.from_xyz_rpy((0.4, 0.1, 0.3), roll=0.2, yaw=1.0)
    back = f.pose_to_world(f.pose_to_table(pose))  # poses are rounded to a nanometre at the boundary
    np.testing.assert_allclose(back.as_matrix(), pose.as_matrix(), atol=1e-8)
    ws = WorkspaceLimits(x=(0.2, 0.8), y=(-0.4, 0.4), z=(0.005, 0.5))
    moved = TableFrame(frame_move(0.3, -0.2, 0.8, 90.0)).workspace_to_table(ws)
    # table x = world y - (-0.2), table y = -(world x - 0.3), table z = world z - 0.8
    np.testing.assert_allclose([*moved.x, *moved.y, *moved.z], [-0.2, 0.6, -0.5, 0.1, -0.795, -0.3], atol=1e-12)


@pytest.mark.parametrize("yaw", [30.0, 45.0, 135.0])
def test_a_workspace_seen_at_an_odd_yaw_keeps_its_heights_and_its_planning_box_stays_inside(yaw):
    """Turned 30, 45 or 135 degrees about z: the planning box keeps the height range exactly (a yaw cannot change
    a height) and its corners all map back inside the world box."""
    f = TableFrame(frame_move(0.1, 0.0, 0.0, yaw))
    ws = WorkspaceLimits(x=(0.2, 0.8), y=(-0.4, 0.4), z=(0.005, 0.5))
    t = f.workspace_to_table(ws)
    assert t.z == pytest.approx(ws.z, abs=1e-9)
    corners = np.array([[x, y, z] for x in t.x for y in t.y for z in t.z])
    for c in f.point_to_world(corners):
        assert ws.violation(c) is None


@pytest.mark.parametrize("yaw", [30.0, 45.0, 135.0])
def test_the_largest_rectangle_inside_a_turned_one_has_its_corners_on_the_boundary(yaw):
    """inscribed_rectangle beats every rectangle of a fine search, and each of its corners is inside."""
    from simpact.core.frames import inscribed_rectangle

    a, b, th = 0.3, 0.4, np.radians(yaw)
    hx, hy = inscribed_rectangle(a, b, th)
    c, s = abs(np.cos(th)), abs(np.sin(th))
    assert hx * c + hy * s <= a + 1e-12 and hx * s + hy * c <= b + 1e-12
    grid = np.linspace(1e-3, 0.5, 400)
    X, Y = np.meshgrid(grid, grid)
    ok = (X * c + Y * s <= a) & (X * s + Y * c <= b)
    assert hx * hy >= float((X * Y)[ok].max()) - 1e-9


@pytest.mark.parametrize("yaw", [30.0, 45.0, 135.0])
def test_a_moved_world_keeps_its_very_workspace_and_the_planner_plans_in_it(yaw):
    """The moved observation's workspace is the robot's box, turned (the same points inside and outside), and the
    planning box measured from it is the lab's own box: nothing is inscribed twice."""
    with make("non_toppling_push", seed=100) as world:
        obs = world.observe()
        moved = MovedFrame(world, frame_move(0.3, -0.2, 0.8, yaw)).move_observation(obs)
    T = frame_move(0.3, -0.2, 0.8, yaw)
    rng = np.random.default_rng(0)
    pts = rng.uniform([0.1, -0.5, -0.05], [0.9, 0.5, 0.6], size=(500, 3))
    moved_pts = pts @ T[:3, :3].T + T[:3, 3]
    assert [obs.workspace.violation(p) is None for p in pts] == [
        moved.workspace.violation(q) is None for q in moved_pts
    ]
    planning = estimate_table_frame(moved).workspace_to_table(moved.workspace)
    np.testing.assert_allclose(
        [*planning.x, *planning.y, *planning.z], [*obs.workspace.x, *obs.workspace.y, *obs.workspace.z], atol=1e-3
    )


@pytest.mark.parametrize("task", RIGID + DEFORMABLE)
def test_perception_finds_the_same_objects_in_a_moved_frame(task):
    """Translated by (0.3, -0.2, 0.8) m and rotated 90 degrees about z, every object's planning-frame position
    stays within 2 mm of the lab-frame one, and the measured table frame is the move itself."""
    with make(task, seed=100) as world:
        obs = world.observe()
        ref = _positions(perceive(obs))
        for name, T in MOVES.items():
            moved = MovedFrame(world, T).move_observation(obs)
            per = perceive(moved)
            np.testing.assert_allclose(per.frame.T_world_table[:3, 3], T[:3, 3], atol=0.002, err_msg=name)
            got = _positions(per)
            assert set(got) == set(ref), name
            for k in ref:
                np.testing.assert_allclose(got[k], ref[k], atol=0.002, err_msg=f"{name}: {k}")


@pytest.mark.parametrize(
    "task,yaw",
    [
        ("non_toppling_push", 90.0),
        ("avoid_obstacle", 90.0),
        ("non_toppling_push", 30.0),
        ("non_toppling_push", 45.0),
        ("non_toppling_push", 135.0),
    ],
)
def test_the_offline_plan_in_a_moved_frame_is_the_moved_plan(task, yaw):
    """The chosen waypoints for the moved observation are the lab-frame ones moved (within 2 mm, 0.5 deg; in
    fact to a nanometre: the planning-frame observation is the same bits in both)."""
    from simpact.planning import PlannerConfig, plan

    cfg = PlannerConfig(k=4, k_max=5, workers=0, record={"screenshots": False})
    with make(task, seed=100) as world:
        obs = world.observe()
        ref = plan(obs, config=cfg)
        T = frame_move(0.3, -0.2, 0.8, yaw)
        got = plan(MovedFrame(world, T).move_observation(obs), config=cfg)
    assert len(got.waypoints) == len(ref.waypoints) > 0
    for a, b in zip(got.waypoints, ref.waypoints):
        Tb = T @ b.pose.as_matrix()
        np.testing.assert_allclose(a.pose.position, Tb[:3, 3], atol=0.002)
        cos = (np.trace(a.pose.as_matrix()[:3, :3].T @ Tb[:3, :3]) - 1) / 2
        assert np.degrees(np.arccos(np.clip(cos, -1, 1))) < 0.5
        assert a.gripper_width_m == pytest.approx(b.gripper_width_m, abs=1e-9)


def test_the_demo_succeeds_in_a_moved_frame_as_in_the_lab_frame(tmp_path):
    """The whole loop (observe, perceive, plan, execute, judge) on a lab task seen translated and rotated."""
    from simpact.planning import PlannerConfig
    from simpact.planning.replan import ReplanConfig, plan_and_execute
    from simpact.vlm import get

    cfg = ReplanConfig(max_attempts=2, planner=PlannerConfig(k=4, k_max=6, workers=0))
    with MovedFrame(make("non_toppling_push", seed=100), MOVES["rotated"]) as world:
        r = plan_and_execute(world, get("offline"), cfg, run_dir=tmp_path)
    assert r.world_success
    frame = (tmp_path / "attempt_1" / "frame.json").read_text()
    assert '"yaw_deg": 90.0' in frame


def test_a_table_tilted_by_a_calibration_error_still_gives_a_usable_scene():
    """The world's z tilted 1.5 degrees from gravity: the planning frame follows the table (tilt measured within
    0.2 deg) and every object is found within 3 mm of where an untilted camera puts it."""
    with make("bowl_stacking", seed=100) as world:
        obs = world.observe()
        ref = _positions(perceive(obs))
        tilted = MovedFrame(world, frame_move(0.0, 0.0, 0.8, roll_deg=1.5)).move_observation(obs)
        per = perceive(tilted)
    assert abs(per.frame.tilt_deg - 1.5) < 0.2
    got = _positions(per)
    for k in ref:
        np.testing.assert_allclose(got[k], ref[k], atol=0.003, err_msg=k)


@pytest.fixture(scope="module")
def lab_obs():
    with make("non_toppling_push", seed=100) as world:
        yield world.observe()


def test_a_world_to_camera_matrix_is_refused_naming_the_convention(lab_obs):
    """An inverted T_world_cam puts the depth above the camera or makes the table tilt: the error says invert."""
    from dataclasses import replace

    cam = lab_obs.camera
    bad = replace(lab_obs, camera=type(cam).from_matrix(cam.intrinsics, np.linalg.inv(cam.T), cam.name))
    with pytest.raises(ObservationError, match="camera-to-world"):
        estimate_table_frame(bad)


def test_a_camera_in_opengl_axes_is_refused_naming_the_convention(lab_obs):
    """T_world_cam with OpenGL axes (y up, z backward) is refused with the conversion to OpenCV axes."""
    from dataclasses import replace

    cam = lab_obs.camera
    gl = cam.T @ np.diag([1.0, -1.0, -1.0, 1.0])
    bad = replace(lab_obs, camera=type(cam).from_matrix(cam.intrinsics, gl, cam.name))
    with pytest.raises(ObservationError, match="OpenGL"):
        estimate_table_frame(bad)


def test_a_gripper_in_another_frame_is_refused_before_any_vlm_call(lab_obs):
    """Camera and workspace moved to z = 0.8 m but the gripper left in the old frame: refused, naming robot.json's
    gripper, before planning asks the VLM anything."""
    from simpact.planning import plan

    moved = MovedFrame(make("non_toppling_push", seed=100), MOVES["translated"]).move_observation(lab_obs)
    from dataclasses import replace

    bad = replace(moved, gripper=lab_obs.gripper)

    class NoCalls:
        name, model = "nocalls", "x"

        def complete(self, request):
            raise AssertionError("the VLM was called")

    with pytest.raises(ObservationError, match="gripper"):
        plan(bad, vlm=NoCalls())


def test_a_gripper_outside_the_workspace_is_an_up_front_error(lab_obs):
    """A start pose 20 cm outside the workspace fails before planning, naming the workspace."""
    from dataclasses import replace

    from simpact.planning import plan

    g = lab_obs.gripper
    bad = replace(
        lab_obs,
        gripper=GripperState(pose=Pose(position=(1.2, 0.0, 0.3), quat_wxyz=g.pose.quat_wxyz), width_m=g.width_m),
    )
    with pytest.raises(ObservationError, match="outside the workspace"):
        plan(bad)


@pytest.mark.slow
@pytest.mark.parametrize("task", RIGID + DEFORMABLE)
def test_every_tasks_offline_plan_in_a_moved_frame_is_the_moved_plan(task):
    """All seven tasks (slow: MPM rollouts): the chosen waypoints in the translated and rotated frame are the
    lab-frame ones moved, within 2 mm."""
    from simpact.planning import PlannerConfig, plan

    cfg = PlannerConfig(k=2, k_max=3, workers=0, record={"screenshots": False})
    with make(task, seed=100) as world:
        obs = world.observe()
        ref = plan(obs, config=cfg)
        T = MOVES["rotated"]
        got = plan(MovedFrame(world, T).move_observation(obs), config=cfg)
    assert len(got.waypoints) == len(ref.waypoints) > 0
    for a, b in zip(got.waypoints, ref.waypoints):
        np.testing.assert_allclose(a.pose.position, (T @ b.pose.as_matrix())[:3, 3], atol=0.002)


def test_moving_an_observation_keeps_the_gripper_width_and_tool():
    """The paddle tool and the opening width survive the move into the table frame (only the pose moves)."""
    from dataclasses import replace

    from simpact.core.observation import Observation
    from simpact.core.types import CameraIntrinsics, CameraSpec

    K = CameraIntrinsics(fx=500.0, fy=500.0, cx=32.0, cy=24.0, width=64, height=48)
    obs = Observation(
        rgb=np.zeros((48, 64, 3), np.uint8),
        depth_m=np.ones((48, 64), np.float32),
        camera=CameraSpec.look_at((1.0, 0.0, 0.6), (0.5, 0.0, 0.0), K),
        instruction="x",
        gripper=GripperState(
            pose=Pose(position=(0.4, 0.0, 0.3), quat_wxyz=(0.0, 1.0, 0.0, 0.0)), width_m=0.07, tool="paddle"
        ),
    )
    moved = TableFrame(frame_move(0.3, -0.2, 0.8, 90.0)).observation_to_table(replace(obs))
    assert moved.gripper.tool == "paddle" and moved.gripper.width_m == 0.07
    assert moved.gripper.pose != obs.gripper.pose
