import json

import numpy as np
import pytest

from simpact.actions import (
    Descend,
    Grasp,
    GripperControl,
    Lift,
    Move,
    MoveDelta,
    Push,
    Release,
    Rotate,
    action_to_waypoints,
    parse_proposals,
)
from simpact.actions.action2pose import MotionLimits
from simpact.actions.plan_file import load_plan
from simpact.core import geometry as geo
from simpact.core.scene import DOWNWARD_QUAT_WXYZ
from simpact.core.types import GripperState, Pose, WorkspaceLimits
from simpact.errors import ActionParseError, WorkspaceViolation

START = GripperState(pose=Pose(position=(0.4, 0.0, 0.2), quat_wxyz=DOWNWARD_QUAT_WXYZ), width_m=0.1)


def test_translation_deltas_accumulate_in_the_world_frame():
    """PUSH, MOVE, LIFT and DESCEND add their deltas to the TCP position in order (1e-12)."""
    acts = [
        Push(delta_x=0.1, delta_y=-0.05),
        Move(delta_x=0.01, delta_y=0.02, delta_z=-0.03),
        Lift(delta_z=0.05),
        Descend(delta_z=0.02),
    ]
    wps = action_to_waypoints(acts, START)
    expected = np.cumsum([[0.1, -0.05, 0], [0.01, 0.02, -0.03], [0, 0, 0.05], [0, 0, -0.02]], axis=0) + [0.4, 0, 0.2]
    np.testing.assert_allclose([w.pose.position for w in wps], expected, atol=1e-12)


def test_lift_and_descend_take_the_magnitude_of_delta_z():
    """The direction is in the name: LIFT(-0.05) still goes up, DESCEND(0.05) goes down."""
    up, down = action_to_waypoints([Lift(delta_z=-0.05), Descend(delta_z=0.05)], START)
    assert up.pose.position[2] == pytest.approx(0.25)
    assert down.pose.position[2] == pytest.approx(0.2)


def test_rotate_changes_only_the_yaw_and_grasp_release_only_the_width():
    """ROTATE keeps position, tilt and width; GRASP/RELEASE keep the pose."""
    w_rot, w_grasp, w_rel = action_to_waypoints([Rotate(delta_yaw=0.5), Grasp(width=0.02), Release()], START)
    assert w_rot.pose.position == START.pose.position and w_rot.gripper_width_m == 0.1
    r0, p0, y0 = geo.quat_to_rpy(START.pose.q)
    r1, p1, y1 = geo.quat_to_rpy(w_rot.pose.q)
    R0, R1 = geo.quat_to_matrix(START.pose.q), geo.quat_to_matrix(w_rot.pose.q)
    np.testing.assert_allclose(R1[:, 2], R0[:, 2], atol=1e-12)  # approach axis unchanged (still pointing down)
    np.testing.assert_allclose(geo.rpy_to_matrix(0, 0, 0.5) @ R0, R1, atol=1e-12)
    assert w_grasp.pose == w_rot.pose and w_grasp.gripper_width_m == 0.02
    assert w_rel.pose == w_rot.pose and w_rel.gripper_width_m == 0.1


def test_optimizer_move_applies_a_world_frame_rpy_delta():
    """move(delta_roll, delta_pitch, delta_yaw) pre-multiplies Rz Ry Rx to the orientation."""
    (w,) = action_to_waypoints([MoveDelta(delta_x=0.01, delta_roll=0.1, delta_pitch=-0.2, delta_yaw=0.3)], START)
    np.testing.assert_allclose(
        geo.quat_to_matrix(w.pose.q), geo.rpy_to_matrix(0.1, -0.2, 0.3) @ START.pose.as_matrix()[:3, :3], atol=1e-12
    )
    (g,) = action_to_waypoints([GripperControl(width=0.03)], START)
    assert g.gripper_width_m == 0.03


def test_durations_follow_distance_and_speed_limits():
    """A 12 cm push at 0.12 m/s lasts 1 s; a tiny move lasts the minimum duration."""
    lim = MotionLimits(linear_speed_m_s=0.12, min_duration_s=0.3)
    long, short = action_to_waypoints([Push(delta_x=0.12), Push(delta_x=0.001)], START, limits=lim)
    assert long.duration_s == pytest.approx(1.0)
    assert short.duration_s == pytest.approx(0.3)


def test_actions_leaving_the_workspace_are_rejected_with_a_reason():
    """The error names the action, the axis and the limit, for the VLM's repair prompt."""
    with pytest.raises(WorkspaceViolation, match=r"action 1 .*z=.*below the workspace minimum") as e:
        action_to_waypoints([Push(delta_x=0.05), Descend(delta_z=0.5)], START, workspace=WorkspaceLimits())
    assert e.value.index == 1


def test_paper_json_parses_in_both_formats():
    """The sampling format and the optimizer's move/gripper_control format parse into typed actions."""
    text = json.dumps(
        {
            "action_proposals": [
                {
                    "description": "a",
                    "action_sequence": [
                        {"type": "PUSH", "delta_x": 0.1, "delta_y": 0, "reasoning": "r"},
                        {"type": "RELEASE"},
                    ],
                },
                {
                    "description": "b",
                    "action_sequence": [
                        {
                            "type": "move",
                            "delta_x": 0.1,
                            "delta_y": 0,
                            "delta_z": 0,
                            "delta_roll": 0,
                            "delta_pitch": 0,
                            "delta_yaw": 0.2,
                        },
                        {"type": "gripper_control", "width": 0.0},
                    ],
                },
            ]
        }
    )
    ps = parse_proposals(f"Here is my plan:\n```json\n{text}\n```")
    assert [type(a) for a in ps.action_proposals[0].action_sequence] == [Push, Release]
    assert [type(a) for a in ps.action_proposals[1].action_sequence] == [MoveDelta, GripperControl]


@pytest.mark.parametrize(
    "item, match",
    [
        ({"type": "JUMP", "delta_z": 1}, "unknown type"),
        ({"type": "LIFT"}, "delta_z"),
        ({"type": "GRASP", "width": 0.5}, "width"),
        ({"type": "PUSH", "delta_x": float("inf")}, "not finite"),
        ({"delta_x": 0.1}, "no string 'type'"),
        ("PUSH", "must be a JSON object"),
    ],
)
def test_malformed_actions_raise_typed_errors_that_keep_the_raw_item(item, match):
    """Unknown types, missing, out-of-range or non-finite fields give ActionParseError with .raw."""
    with pytest.raises(ActionParseError, match=match) as e:
        parse_proposals({"action_proposals": [{"description": "", "action_sequence": [item]}]})
    assert e.value.raw == item or e.value.raw is item


def test_truncated_json_raises_a_parse_error_with_the_text():
    """A reply cut off mid-object is reported as truncated, keeping the raw text."""
    raw = '{"action_proposals": [{"description": "x", "action_sequence": [{"type": "PU'
    with pytest.raises(ActionParseError, match="truncated") as e:
        parse_proposals(raw)
    assert e.value.raw == raw


def test_plan_files_accept_actions_or_waypoints(tmp_path):
    """load_plan reads a proposal file or an explicit waypoint list."""
    p = tmp_path / "plan.json"
    p.write_text(json.dumps([{"type": "LIFT", "delta_z": 0.1}]))
    assert load_plan(p) == (Lift(delta_z=0.1),)
    p.write_text(
        json.dumps(
            {
                "waypoints": [
                    {"position": [0.4, 0, 0.2], "orientation": [0, 1, 0, 0], "gripper_width": 0.05, "duration": 1.0}
                ]
            }
        )
    )
    (w,) = load_plan(p)
    assert w.gripper_width_m == 0.05
