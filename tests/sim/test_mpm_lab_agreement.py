"""The planner's MPM dough against the lab's ground truth: same tool, no gap under the jaws, same outcome."""

from __future__ import annotations

import numpy as np
import pytest

from simpact.core.scene import GripperSpec
from simpact.sim.mpm.config import MPMConfig

pytest.importorskip("warp", reason="the MPM simulator needs the 'mpm' extra: pip install 'simpact[mpm]'")


def test_a_jaw_just_above_the_table_reaches_down_to_it_in_the_mpm_colliders():
    """A paddle whose lower edge is less than one particle spacing up extends to z = 0; higher ones do not."""
    from simpact.core.scene import DOWNWARD_QUAT_WXYZ
    from simpact.sim import gripper_geometry as gg
    from simpact.sim.mpm.problem import build_problem, tool_boxes
    from simpact.sim.mpm.scenes import dough_scene

    prob = build_problem(dough_scene(spacing_m=0.006), MPMConfig())
    for tcp_z, bottom in ((0.0132, 0.0), (0.02, 0.01)):
        jaws = tool_boxes(prob, (0.5, 0.0, tcp_z), DOWNWARD_QUAT_WXYZ, 0.05, "paddle", palm=False)
        for b in jaws:
            np.testing.assert_allclose(b.center_m[2] - b.half_extents_m[2], bottom, atol=1e-9)
            np.testing.assert_allclose(
                b.center_m[2] + b.half_extents_m[2], tcp_z + 2 * gg.JAWS["paddle"].half_extents_m[2] - 0.01, atol=1e-9
            )


def test_the_mpm_tool_friction_is_the_larger_of_the_material_and_the_jaws():
    """As in MuJoCo, contact friction is the maximum of the two surfaces' coefficients."""
    from simpact.sim.mpm.problem import build_problem
    from simpact.sim.mpm.scenes import dough_scene

    s = dough_scene(spacing_m=0.006)
    s = s.model_copy(update={"gripper": GripperSpec(start=s.gripper.start, tool="paddle", finger_friction=1.0)})
    assert build_problem(s, MPMConfig()).tool_friction == pytest.approx(max(1.0, s.deformables[0].material.friction))


def test_the_lab_reports_its_tool_and_the_planner_scene_carries_it():
    """shape_dough's proprioception says "paddle", and perception copies it into the scene's gripper."""
    from simpact.lab import make
    from simpact.perception.pipeline import perceive

    with make("shape_dough", seed=1) as w:
        obs = w.observe()
        assert obs.gripper.tool == "paddle"
        assert perceive(obs).scene.gripper.tool == "paddle"


def test_the_reference_two_squeeze_plan_ends_about_as_square_in_the_mpm_as_in_the_lab():
    """Dev seed 1: the lab's reference plan through the lab and through MPM on the perceived scene; final side
    ratios within 0.3 (measured 1.01 lab, 1.25 MPM) and on the same side of the 1.5 success gate."""
    from simpact.lab import make
    from simpact.lab.tasks.shape_dough import SIDE_RATIO_MAX
    from simpact.perception.pipeline import perceive
    from simpact.sim.factory import make_simulator
    from simpact.sim.measures.particles import dough_side_ratio

    with make("shape_dough", seed=1) as w:
        obs = w.observe()
        scene = perceive(obs).scene
        plan = w.reference_solution()
        w.execute(plan)
        lab = dough_side_ratio(w.deformable_points()["play_doh"])["ratio"]
    sim = make_simulator(scene)
    ro = sim.rollout(sim.initial_state(), plan)
    assert ro.ok, ro.failure
    mpm = dough_side_ratio(ro.final_state.x_m)["ratio"]
    np.testing.assert_allclose(mpm, lab, atol=0.3)
    assert (mpm <= SIDE_RATIO_MAX) == (lab <= SIDE_RATIO_MAX)
