"""LIBERO through its bridge: the camera's depth puts the support (table or floor) at its true height and objects
on their surfaces, the reported TCP frame is the one the controller turns (robosuite's end-effector quaternion and
its OSC site differ by 90 degrees about z), absolute waypoints are tracked, the verdict is LIBERO's own
``check_success()``, and the seed picks the initial state. Needs ``simpact worlds install libero``."""

from __future__ import annotations

import numpy as np
import pytest

from simpact.core import geometry as geo
from simpact.core.types import Pose, Waypoint
from simpact.worlds import registry
from simpact.worlds.bridge import venvs

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not venvs.installed("libero"), reason="simpact worlds install libero"),
]


def _wp(xyz, quat, width=0.079, dur=1.0):
    return Waypoint(
        pose=Pose(position=tuple(float(v) for v in xyz), quat_wxyz=tuple(float(v) for v in quat)),
        gripper_width_m=width,
        duration_s=dur,
    )


@pytest.mark.parametrize("task,support_m", [("libero_spatial/0", 0.9), ("libero_object/0", 0.0)])
def test_the_back_projected_support_is_flat_at_its_true_height(task, support_m):
    """Table-top pixels (spatial) or floor pixels (object) back-project to the support's height within 1 mm."""
    with registry.make(f"libero:{task}", seed=100) as w:
        obs = w.observe()
        assert abs(w.support_z_m - support_m) < 1e-3
    P = obs.points_world().reshape(-1, 3)
    P = P[np.isfinite(P[:, 2])]
    on = P[np.abs(P[:, 2] - support_m) < 0.01]
    assert len(on) > 50_000
    assert abs(float(np.median(on[:, 2])) - support_m) < 0.001


def test_the_instruction_and_the_initial_state_come_from_the_benchmark():
    """The BDDL's language is the instruction; seeds 100 and 150 pick the same initial state, 101 another."""
    with registry.make("libero:libero_object/0", seed=100) as w:
        assert w.instruction == "Pick the alphabet soup and place it in the basket."  # the BDDL's language
        a = {o["name"]: np.asarray(o["position_m"]) for o in w.ground_truth()}
        w.reset(150)
        b = {o["name"]: np.asarray(o["position_m"]) for o in w.ground_truth()}
        w.reset(101)
        c = {o["name"]: np.asarray(o["position_m"]) for o in w.ground_truth()}
        assert w.state_index == 1
    assert all(np.allclose(a[n], b[n], atol=1e-4) for n in a)
    assert any(np.linalg.norm(a[n] - c[n]) > 0.004 for n in a)  # LIBERO-Object's states differ by millimetres


def test_the_reported_tcp_frame_is_the_one_the_controller_turns():
    """Commanding the TCP 30 degrees about z turns the reported TCP by 30 degrees (not 120 or -60, as the
    controller's site frame would), and the jaws open along the reported y axis."""
    with registry.make("libero:libero_spatial/0", seed=100) as w:
        start = w.observe().gripper.pose
        R0 = geo.quat_to_matrix(np.asarray(start.quat_wxyz))
        R1 = geo.rpy_to_matrix(0.0, 0.0, np.radians(30.0)) @ R0
        target = np.asarray(start.position) + [0.05, 0.05, -0.05]
        ex = w.execute([_wp(target, geo.matrix_to_quat(R1), width=0.04, dur=1.5)])
        got = ex.observation.gripper
    assert ex.ok, ex.failure
    assert np.linalg.norm(np.asarray(got.pose.position) - target) < 0.005
    Rg = geo.quat_to_matrix(np.asarray(got.pose.quat_wxyz))
    assert np.degrees(np.arccos(np.clip((np.trace(Rg.T @ R1) - 1) / 2, -1, 1))) < 1.0
    assert abs(got.width_m - 0.04) < 0.004


def test_the_verdict_is_liberos_own_success_and_a_far_waypoint_is_refused():
    """Nothing done: check_success() is false; a waypoint outside the workspace is refused before any motion."""
    with registry.make("libero:libero_object/0", seed=100) as w:
        v = w.verdict()
        assert not v.success and "in(alphabet_soup_1" in v.reason
        before = w.observe().gripper.pose.position
        q = w.observe().gripper.pose.quat_wxyz
        out = w.execute([_wp((1.5, 0.0, 0.3), q)])
        after = w.observe().gripper.pose.position
    assert out.failure and "workspace" in out.failure
    assert np.allclose(before, after, atol=1e-3)
