"""The Franka world without a robot: a recorder arm stands in for franky; dry runs, faults and the registry."""

from __future__ import annotations

import io
import textwrap

import pytest

from simpact.core.types import Pose
from simpact.robot.franka import FrankaConfig, FrankaWorld, make_franka
from tests.robot.conftest import DOWN, RecorderArm
from tests.robot.test_safety import LIMITS, wp

PUSH = [
    wp(0.42, 0.08, 0.15),
    wp(0.40, 0.10, 0.04, width=0.0),
    wp(0.60, 0.10, 0.04, width=0.0, duration=4.0),
    wp(0.60, 0.10, 0.15),
]

DRY_RUN = textwrap.dedent("""\
    DRY RUN: nothing was sent to the robot at 172.16.0.2. 4 motion(s) passed the safety layer:
       #      x       y       z   width  duration  distance  t_min
    start +0.450 +0.000 +0.300
       1 +0.420 +0.080 +0.150  0.080     2.00s    0.173m   0.94s
       2 +0.400 +0.100 +0.040  0.000     2.00s    0.114m   0.70s
       3 +0.600 +0.100 +0.040  0.000     4.00s    0.200m   1.05s
       4 +0.600 +0.100 +0.150  0.080     2.00s    0.110m   0.69s
    top-down (x forward = up, y left = left), workspace x 0.25..0.75 m, y -0.35..0.35 m, floor z = 0.030 m:
    ###########################################
    #                                         #
    #                                         #
    #                                         #
    #                                         #
    #                                         #
    #                                         #
    #              3                          #
    #              .                          #
    #              .                          #
    #              .                          #
    #              .                          #
    #              .                          #
    #              .   ..S                    #
    #              .1...                      #
    #              2.                         #
    #                                         #
    #                                         #
    #                                         #
    #                                         #
    #                                         #
    #                                         #
    ###########################################
    """)


def make(arm, tmp_path, dry_run=None, out=None) -> FrankaWorld:
    cfg = FrankaConfig(host="172.16.0.2", safety=LIMITS, dry_run=dry_run, state_dir=str(tmp_path / "state"))
    return FrankaWorld("push the box forward", cfg, arm=arm, out=out)


@pytest.fixture
def arm(start_pose) -> RecorderArm:
    return RecorderArm(start_pose)


def test_the_dry_run_prints_exactly_the_motions_and_the_top_down_path(arm, tmp_path):
    """The printout is the golden text above (the start S, waypoints 1-3 with 4 under 3, the path in dots, x up)."""
    out = io.StringIO()
    ex = make(arm, tmp_path, dry_run=True, out=out).execute(PUSH)
    assert out.getvalue() == DRY_RUN
    assert ex.failure.startswith("dry run") and arm.moves == []


def test_the_first_execution_for_a_host_is_a_dry_run_and_the_next_one_moves(arm, tmp_path):
    """dry_run=None: the first execute() only prints; it leaves a marker, and the second sends every waypoint."""
    out = io.StringIO()
    w = make(arm, tmp_path, out=out)
    first = w.execute(PUSH)
    assert first.failure.startswith("dry run") and arm.moves == [] and "DRY RUN" in out.getvalue()
    second = w.execute(PUSH)
    assert second.ok and len(arm.moves) == 4
    assert make(RecorderArm(arm.pose), tmp_path, dry_run=True).execute(PUSH[:1]).failure.startswith("dry run")


def test_an_exception_in_a_motion_stops_the_arm_and_is_the_fault(start_pose, tmp_path):
    """The second motion raises: the arm is stopped, no third motion is sent, and the fault names the error."""
    arm = RecorderArm(start_pose, fail_at=1)
    ex = make(arm, tmp_path, dry_run=False).execute(PUSH)
    assert len(arm.moves) == 2 and arm.stops == 1
    assert "waypoint 2/4" in ex.failure and "cartesian_reflex" in ex.failure


def test_a_reflex_reported_after_a_motion_is_a_fault(start_pose, tmp_path):
    """The robot reports an error after the first motion: the loop stops there."""
    arm = RecorderArm(start_pose, reflex_at=0)
    ex = make(arm, tmp_path, dry_run=False).execute(PUSH)
    assert len(arm.moves) == 1 and arm.stops == 1 and "reflex" in ex.failure


def test_a_tcp_far_from_its_waypoint_is_a_fault(start_pose, tmp_path):
    """A TCP 3 cm short of the target (over max_tracking_error_m = 2 cm) stops the arm after that motion."""
    arm = RecorderArm(start_pose, miss_m=0.03)
    ex = make(arm, tmp_path, dry_run=False).execute(PUSH)
    assert len(arm.moves) == 1 and "30 mm from the target" in ex.failure


def test_an_interrupt_stops_the_arm_and_propagates(start_pose, tmp_path):
    """Ctrl-C during a motion stops the arm, is recorded, and still ends the loop."""
    arm = RecorderArm(start_pose, interrupt_at=0)
    w = make(arm, tmp_path, dry_run=False)
    with pytest.raises(KeyboardInterrupt):
        w.execute(PUSH)
    assert arm.stops == 1 and w.history[-1]["failure"].startswith("interrupted")


def test_observe_without_a_calibrated_camera_names_the_config_fields(arm, tmp_path):
    """A world without a camera says which config fields to set."""
    with pytest.raises(Exception, match="calibration"):
        make(arm, tmp_path).observe()


def test_the_factory_reads_the_config_file_and_refuses_a_typo(arm, tmp_path):
    """make_franka reads the JSON config (options on top); an unknown field is an error listing the valid ones."""
    p = tmp_path / "franka.json"
    p.write_text('{"host": "10.0.0.2", "camera": "none", "safety": {"table_z_m": 0.01}}')
    w = make_franka("push_the_box_forward", config=str(p), arm=arm, dry_run=False)
    assert (w.config.host, w.limits.table_z_m, w.instruction) == ("10.0.0.2", 0.01, "push the box forward")
    p.write_text('{"hots": "10.0.0.2"}')
    with pytest.raises(Exception, match="valid fields: host"):
        make_franka("push", config=str(p), arm=arm)


def test_the_franka_world_is_registered_under_its_entry_point():
    """`--world franka:...` finds make_franka through the simpact.worlds entry-point group."""
    from simpact.worlds import registry

    assert registry.factory("franka") is make_franka


def test_the_observed_gripper_is_the_arms_tcp_and_width(tmp_path):
    """gripper_state() reports the arm's TCP pose and the hand's width."""
    arm = RecorderArm(Pose(position=(0.5, 0.1, 0.2), quat_wxyz=DOWN), width=0.031)
    g = make(arm, tmp_path).gripper_state()
    assert g.pose.position == (0.5, 0.1, 0.2) and g.width_m == pytest.approx(0.031)


@pytest.mark.slow
def test_the_planning_loop_plans_for_the_franka_world_dry_runs_first_then_moves(tmp_path):
    """plan_and_execute on the Franka world (a lab observation as the camera's frames, a recorder arm): the first
    run prints the plan and stops at the dry run with nothing sent; the second sends the planned waypoints."""
    from simpact.lab import registry as lab
    from simpact.offline.backend import OfflineBackend
    from simpact.planning.config import PlannerConfig
    from simpact.planning.replan import ReplanConfig, plan_and_execute
    from simpact.robot.camera import Frame
    from simpact.robot.safety import SafetyLimits

    task = lab.make("non_toppling_push", seed=0)
    obs = task.observe()

    class Canned:
        def capture(self):
            return Frame(obs.rgb, obs.depth_m, obs.camera.intrinsics)

        def close(self):
            pass

    arm = RecorderArm(obs.gripper.pose, width=obs.gripper.width_m)
    cfg = FrankaConfig(host="lab", safety=SafetyLimits(workspace=obs.workspace), state_dir=str(tmp_path / "s"))
    out = io.StringIO()
    world = FrankaWorld(task.instruction, cfg, arm=arm, camera=Canned(), T_world_cam=obs.camera.T, out=out)
    config = ReplanConfig(max_attempts=1, planner=PlannerConfig(k=2, k_max=2, workers=0))
    first = plan_and_execute(world, OfflineBackend(), config)
    assert first.attempts[0].note.startswith("execution failed: dry run") and arm.moves == []
    assert out.getvalue().startswith("DRY RUN") and "motion(s) passed the safety layer" in out.getvalue()
    second = plan_and_execute(world, OfflineBackend(), config)
    planned = second.attempts[0].plan.waypoints
    assert world.history[-1]["failure"] is None and [s.target for s in arm.moves] == [w.pose for w in planned]
