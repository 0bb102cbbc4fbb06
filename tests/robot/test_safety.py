"""The safety layer: every limit refuses what it should, and no waypoint outside the limits reaches the motion
call (a recorder stands in for franky's move)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from simpact.core import geometry as geo
from simpact.core.types import Pose, Waypoint, WorkspaceLimits
from simpact.robot.franka import FrankaConfig, FrankaWorld
from simpact.robot.safety import SafePlan, SafetyLimits, SafetyViolation, check_plan, min_rest_to_rest_time
from tests.robot.conftest import DOWN, RecorderArm

LIMITS = SafetyLimits(
    workspace=WorkspaceLimits(x=(0.25, 0.75), y=(-0.35, 0.35), z=(0.0, 0.5)),
    table_z_m=0.02,
    table_margin_m=0.01,
    max_speed_m_s=0.25,
    max_accel_m_s2=1.0,
    max_angular_speed_rad_s=1.0,
    max_angular_accel_rad_s2=4.0,
    max_step_m=0.2,
)


def wp(x, y, z, width=0.08, duration=2.0, yaw=0.0) -> Waypoint:
    q = geo.quat_multiply(geo.yaw_quat(yaw), np.array(DOWN))
    return Waypoint(pose=Pose(position=(x, y, z), quat_wxyz=tuple(q)), gripper_width_m=width, duration_s=duration)


def world(arm, tmp_path, dry_run=False, limits=LIMITS) -> FrankaWorld:
    cfg = FrankaConfig(host="fake", safety=limits, dry_run=dry_run, state_dir=str(tmp_path / "state"))
    return FrankaWorld("push the box", cfg, arm=arm)


# --- an independent oracle: the distance a rest-to-rest move can cover in time T within (v_max, a_max) --------
def max_distance(T: float, v: float, a: float) -> float:
    return a * T * T / 4.0 if T <= 2.0 * v / a else v * (T - v / a)


def oracle_ok(start: Pose, wps: list[Waypoint], lim: SafetyLimits) -> bool:
    prev = start
    for w in wps:
        p = np.array(w.pose.position)
        box = lim.workspace
        inside = all(getattr(box, ax)[0] <= p[i] <= getattr(box, ax)[1] for i, ax in enumerate("xyz"))
        d = float(np.linalg.norm(p - np.array(prev.position)))
        dot = abs(float(np.dot(prev.quat_wxyz, w.pose.quat_wxyz)))
        ang = 2.0 * math.acos(min(1.0, dot))
        if not (
            inside
            and p[2] >= lim.table_z_m + lim.table_margin_m
            and d <= lim.max_step_m
            and d <= max_distance(w.duration_s, lim.max_speed_m_s, lim.max_accel_m_s2) + 1e-6
            and ang <= max_distance(w.duration_s, lim.max_angular_speed_rad_s, lim.max_angular_accel_rad_s2) + 1e-6
        ):
            return False
        prev = w.pose
    return True


@st.composite
def plans(draw) -> list[Waypoint]:
    """Walks from the start in random steps (a few cm to 25 cm, fast or slow, turning): near every limit's edge,
    so that some plans pass and some break one limit or several."""
    x, y, z, yaw = 0.45, 0.0, 0.3, 0.0
    out = []
    for _ in range(draw(st.integers(1, 6))):
        step = draw(st.tuples(*[st.floats(-0.15, 0.15)] * 3))
        x, y, z = x + step[0], y + step[1], z + step[2] - 0.03
        yaw += draw(st.floats(-0.6, 0.6))
        out.append(wp(x, y, z, width=draw(st.floats(0.0, 0.1)), duration=draw(st.floats(0.1, 2.0)), yaw=yaw))
    return out


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(wps=plans())
def test_no_waypoint_outside_the_limits_reaches_the_motion_call(wps, tmp_path, start_pose):
    """Random plans: a plan the oracle rejects sends nothing; an accepted one sends every waypoint, each within
    the limits; the check is all-or-nothing, before the first motion."""
    arm = RecorderArm(start_pose)
    ex = world(arm, tmp_path).execute(wps)
    if oracle_ok(start_pose, wps, LIMITS):
        assert ex.ok, ex.failure
        assert [s.target for s in arm.moves] == [w.pose for w in wps]
    else:
        assert not ex.ok and ex.failure.startswith("safety layer refused the plan")
        assert arm.moves == []
    for s in arm.moves:
        assert LIMITS.effective_workspace().violation(s.target.position) is None
        assert s.distance_m <= LIMITS.max_step_m + 1e-9
        assert s.distance_m <= max_distance(s.duration_s, LIMITS.max_speed_m_s, LIMITS.max_accel_m_s2) + 1e-6
        assert s.width_m <= LIMITS.gripper_max_width_m


@given(d=st.floats(0.0, 2.0), v=st.floats(0.01, 2.0), a=st.floats(0.01, 10.0))
def test_the_shortest_rest_to_rest_time_covers_exactly_the_distance(d, v, a):
    """t_min(d) inverts the distance a (v, a)-limited rest-to-rest profile covers in a given time."""
    t = min_rest_to_rest_time(d, v, a)
    np.testing.assert_allclose(max_distance(t, v, a), d, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize(
    "bad, limit",
    [
        (wp(0.80, 0.0, 0.2), "workspace"),
        (wp(0.45, 0.0, 0.025), "floor"),  # above the workspace's z_min but inside the 1 cm margin over the table
        (wp(0.45, 0.0, 0.05, duration=3.0), "step"),  # 0.25 m down from the start
        (wp(0.55, 0.0, 0.3, duration=0.3), "speed"),  # 10 cm in 0.3 s: needs 0.63 s at 1 m/s^2
        (wp(0.45, 0.0, 0.3, duration=0.5, yaw=1.2), "angular_speed"),
    ],
)
def test_each_limit_refuses_its_waypoint_by_name(bad, limit, start_pose):
    """A waypoint breaking one limit is refused with that limit's name and index, whatever precedes it."""
    ok = wp(0.45, 0.0, 0.3, duration=1.0)
    with pytest.raises(SafetyViolation) as info:
        check_plan(start_pose, [ok, bad], LIMITS)
    assert (info.value.limit, info.value.index) == (limit, 1)


def test_a_plan_that_fails_late_moves_nothing(tmp_path, start_pose):
    """Three good waypoints then one under the table: the check runs before the first motion, so none is sent."""
    arm = RecorderArm(start_pose)
    ex = world(arm, tmp_path).execute([wp(0.45, 0.0, 0.2), wp(0.5, 0.0, 0.1), wp(0.5, 0.05, 0.1), wp(0.5, 0.05, 0.0)])
    assert "waypoint 4" in ex.failure and "below the floor" in ex.failure
    assert arm.moves == []


def test_a_safe_plan_cannot_be_built_by_hand(start_pose):
    """Only check_plan makes a SafePlan: the motion path accepts nothing that skipped the checks."""
    with pytest.raises(SafetyViolation):
        SafePlan((), LIMITS, start_pose)


def test_widths_beyond_the_hands_stroke_open_it_fully(tmp_path, start_pose):
    """simpact's 0.1 m (fully open) becomes the Franka Hand's 8 cm."""
    arm = RecorderArm(start_pose)
    assert world(arm, tmp_path).execute([wp(0.45, 0.0, 0.25, width=0.1)]).ok
    assert arm.moves[0].width_m == pytest.approx(0.08)


def test_a_floor_above_the_workspace_is_a_config_error():
    """A table height that leaves no room under the workspace top is refused when the limits are built."""
    with pytest.raises(ValueError, match="floor"):
        SafetyLimits(workspace=WorkspaceLimits(z=(0.0, 0.3)), table_z_m=0.3)


@settings(max_examples=300, deadline=None)
@given(d=st.floats(0.0, 0.3), turn=st.floats(0.0, 3.14), start=st.floats(0.0, 6.28))
def test_the_default_limits_pass_waypoints_timed_at_the_planners_own_speeds(d, turn, start):
    """A waypoint timed as simpact's planner times it (MotionLimits: 0.12 m/s, 0.8 rad/s, at least 0.3 s) passes
    the default speed, acceleration, turn and step limits: the defaults never refuse an ordinary plan."""
    from simpact.actions.action2pose import MotionLimits

    m, lim = MotionLimits(), SafetyLimits()
    a = wp(0.4, 0.0, 0.2, yaw=start)
    b = wp(0.4 + d, 0.0, 0.2, yaw=start + turn)
    ang = geo.quat_angle(a.pose.q, b.pose.q)
    duration = max(d / m.linear_speed_m_s, ang / m.angular_speed_rad_s, m.min_duration_s)
    check_plan(a.pose, [b.model_copy(update={"duration_s": duration})], lim)
