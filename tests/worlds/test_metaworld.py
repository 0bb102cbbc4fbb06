"""Meta-World through its bridge: the camera's depth gives the table flat at its true height, absolute waypoints
are tracked by the benchmark's own controller, the verdict is Meta-World's own success, and what the Sawyer
cannot do (leave its hand space, rotate) is refused before it moves. Needs ``simpact worlds install metaworld``."""

from __future__ import annotations

import numpy as np
import pytest

from simpact.core.types import Pose, Waypoint
from simpact.worlds import registry
from simpact.worlds.bridge import venvs

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not venvs.installed("metaworld"), reason="simpact worlds install metaworld"),
]

DOWN = (0.0, 1.0, 0.0, 0.0)  # top-down, jaws along world y: the Sawyer's fixed orientation


def _wp(xyz, width=0.0, dur=1.0, quat=DOWN):
    return Waypoint(
        pose=Pose(position=tuple(float(v) for v in xyz), quat_wxyz=quat), gripper_width_m=width, duration_s=dur
    )


def _table_points(obs, top_m, band_m=0.01):
    P = obs.points_world().reshape(-1, 3)
    P = P[np.isfinite(P[:, 2])]
    on = np.abs(P[:, 2] - top_m) < band_m
    return P[on]


@pytest.mark.parametrize("task,top_m", [("push", 0.0), ("sweep-into", 0.05)])
def test_the_back_projected_table_is_flat_at_its_true_height(task, top_m):
    with registry.make(f"metaworld:{task}", seed=3) as w:
        obs = w.observe()
    T = _table_points(obs, top_m)
    assert len(T) > 20_000  # most of the image is table
    assert abs(float(np.median(T[:, 2])) - top_m) < 0.002
    A = np.column_stack([T[:, 0], T[:, 1], np.ones(len(T))])
    slope = np.linalg.lstsq(A, T[:, 2], rcond=None)[0][:2]
    assert np.degrees(np.arctan(np.linalg.norm(slope))) < 0.2


def test_the_puck_top_is_seen_at_its_true_height_and_place():
    with registry.make("metaworld:push", seed=3) as w:
        obs, gt = w.observe(), w.ground_truth()[0]
    P = obs.points_world().reshape(-1, 3)
    c = np.asarray(gt["position_m"])
    near = P[np.isfinite(P[:, 2]) & (np.linalg.norm(P[:, :2] - c[:2], axis=1) < 0.012)]
    assert len(near) > 10
    assert abs(float(np.percentile(near[:, 2], 90)) - 0.04) < 0.003  # 4 cm puck, top face


def test_a_straight_push_is_tracked_and_moves_the_puck_forward():
    with registry.make("metaworld:push", seed=3) as w:
        p = np.asarray(w.ground_truth()[0]["position_m"])
        plan = [_wp(p + [0, -0.07, 0.08]), _wp(p + [0, -0.07, -0.005]), _wp(p + [0, 0.04, -0.005], dur=2.0)]
        ex = w.execute(plan)
        q = np.asarray(w.ground_truth()[0]["position_m"])
    assert ex.ok and ex.contacts.get("gripper|obj")
    assert np.linalg.norm(np.asarray(ex.observation.gripper.pose.position) - plan[-1].pose.position) < 0.006
    assert 0.05 < q[1] - p[1] < 0.11 and abs(q[0] - p[0]) < 0.02  # forward is world +y


def test_the_verdict_is_meta_worlds_own_success():
    with registry.make("metaworld:push", seed=3) as w:
        assert not w.verdict().success
        p, goal = np.asarray(w.ground_truth()[0]["position_m"]), w.goal_m
        d = (goal - p)[:2] / np.linalg.norm((goal - p)[:2])
        back = p[:2] - 0.05 * d
        end = goal[:2] - 0.03 * d
        ex = w.execute([_wp([*back, 0.08]), _wp([*back, 0.015]), _wp([*end, 0.015], dur=3.0)])
        dist = float(np.linalg.norm(np.asarray(w.ground_truth()[0]["position_m"])[:2] - goal[:2]))
    assert ex.verdict.success == (dist < 0.05)
    assert ex.verdict.success, ex.verdict.reason


def test_waypoints_it_cannot_follow_are_refused_before_any_motion():
    with registry.make("metaworld:push", seed=3) as w:
        before = w.observe().gripper.pose.position
        out = w.execute([_wp((0.0, 0.6, 0.1)), _wp((0.9, 0.6, 0.1))])
        assert out.failure and "workspace" in out.failure
        tilted = Pose.from_xyz_rpy((0.0, 0.6, 0.1), roll=np.pi, pitch=0.5)
        rot = w.execute([_wp((0.0, 0.6, 0.1), quat=tilted.quat_wxyz)])
        assert rot.failure and "cannot rotate" in rot.failure
        after = w.observe().gripper.pose.position
    assert np.allclose(before, after, atol=1e-3)
