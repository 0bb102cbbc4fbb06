"""The lab's deformable task worlds: sweeping (rigid beans), shape_rope (MuJoCo flex rope), shape_dough (flex
Play-Doh). Their success checks on hand-built states, the documented measures on world states, seeding, and the
reference solution against the naive plan."""

from __future__ import annotations

import numpy as np
import pytest

import simpact.lab as lab
from simpact.lab.tasks.shape_dough import SIDE_RATIO_MAX, dough_verdict
from simpact.lab.tasks.shape_rope import rope_verdict
from simpact.lab.tasks.sweeping import SUCCESS_FRACTION, WALL_T_M, sweep_verdict

TASKS = ("sweeping", "shape_rope", "shape_dough")


# --- success checks on hand-built states -------------------------------------------------------------------
def _box_u(width: float, depth: float, n: int = 60) -> np.ndarray:
    """A squared-off U on the table: from (0, 0) out to (depth, 0), across to (depth, width), back to (0, width)."""
    corners = np.array([[0.0, 0.0], [depth, 0.0], [depth, width], [0.0, width]])
    seg = [np.linspace(corners[i], corners[i + 1], n // 3, endpoint=False) for i in range(3)]
    xy = np.vstack([*seg, corners[-1:]])
    return np.column_stack([xy, np.full(len(xy), 0.005)])


@pytest.mark.parametrize(("ratio", "success"), [(0.49, False), (0.5, True), (1.0, True), (2.0, True), (2.05, False)])
def test_rope_success_holds_exactly_for_opening_ratios_in_half_to_two(ratio, success):
    """A U of width w and depth d has opening ratio w / d; success exactly for ratios in [0.5, 2.0]."""
    depth = 0.15
    v = rope_verdict(_box_u(ratio * depth, depth))
    np.testing.assert_allclose(v.metrics["opening_ratio"], ratio, rtol=1e-9)
    np.testing.assert_allclose(v.metrics["depth_m"], depth, rtol=1e-9)
    assert v.success is success


def test_a_straight_rope_and_an_s_shaped_rope_fail_the_u_check():
    """A straight rope is infinitely shallow; an S crosses its chord, so it is no U whatever its ratio."""
    s = np.linspace(0, 1, 40)
    straight = np.column_stack([0.4 * s, np.zeros_like(s), np.full_like(s, 0.005)])
    assert not rope_verdict(straight).success
    snake = np.column_stack([0.3 * s, 0.1 * np.sin(2 * np.pi * s), np.full_like(s, 0.005)])
    v = rope_verdict(snake)
    assert not v.success and not v.metrics["same_side"]


def _rectangle_points(a: float, b: float, yaw: float, n: int = 9) -> np.ndarray:
    g = np.stack(np.meshgrid(np.linspace(-a / 2, a / 2, n), np.linspace(-b / 2, b / 2, n), [0.003, 0.03]), -1)
    P = g.reshape(-1, 3)
    c, s = np.cos(yaw), np.sin(yaw)
    return np.column_stack([0.5 + c * P[:, 0] - s * P[:, 1], 0.1 + s * P[:, 0] + c * P[:, 1], P[:, 2]])


@pytest.mark.parametrize(("ratio", "success"), [(1.0, True), (1.499, True), (1.501, False), (2.4, False)])
def test_dough_success_holds_for_side_ratios_up_to_one_and_a_half(ratio, success):
    """The footprint's minimum-area rectangle gives the sides of a turned rectangle of points; ratio <= 1.5 wins."""
    b = 0.04
    v = dough_verdict(_rectangle_points(ratio * b, b, yaw=0.6))
    np.testing.assert_allclose([v.metrics["side_a_m"], v.metrics["side_b_m"]], [ratio * b, b], atol=1e-9)
    assert v.success is success
    assert SIDE_RATIO_MAX == 1.5


def test_sweep_success_counts_beans_inside_the_box_walls_and_below_their_top():
    """Beans inside the inner footprint count; one past the wall's inner face or above the walls does not; success
    at 95 % or more."""
    center, yaw, depth, width, h = (0.6, -0.1), 0.7, 0.12, 0.15, 0.035
    c, s = np.cos(yaw), np.sin(yaw)
    local = np.array([[x, y] for x in np.linspace(-0.04, 0.04, 5) for y in np.linspace(-0.05, 0.05, 4)])  # 20 in
    world = np.column_stack(
        [
            center[0] + c * local[:, 0] - s * local[:, 1],
            center[1] + s * local[:, 0] + c * local[:, 1],
            np.full(len(local), 0.006),
        ]
    )
    assert sweep_verdict(world, center, yaw, depth, width, h).success
    outside_wall = width / 2 - WALL_T_M + 0.002  # 2 mm past the inner face of the side wall
    stray = np.array([[center[0] - s * outside_wall, center[1] + c * outside_wall, 0.006]])
    above = np.array([[center[0], center[1], h + 0.005]])
    v = sweep_verdict(np.vstack([world, stray]), center, yaw, depth, width, h)
    np.testing.assert_allclose(v.metrics["fraction_inside"], 20 / 21, rtol=1e-12)
    assert v.metrics["beans_outside"] == 1 and v.success  # 95.2 % >= 95 %
    v = sweep_verdict(np.vstack([world, stray, above]), center, yaw, depth, width, h)
    assert v.metrics["beans_outside"] == 2 and not v.success  # 90.9 % < 95 %
    assert SUCCESS_FRACTION == 0.95


# --- world states measured as documented -------------------------------------------------------------------
def test_the_rope_lies_nearly_straight_at_its_length_with_one_end_in_the_clamp():
    """At rest the flex rope keeps its length within 2 %, is far too shallow for a U, and its first point is at the
    clamp's face."""
    with lab.make("shape_rope", seed=1) as w:
        c = w.centerline()
        v = w.verdict()
        np.testing.assert_allclose(v.metrics["length_m"], w.length, rtol=0.02)
        assert v.metrics["opening_ratio"] > 5.0 and not v.success
        clamp = w.object_pose("clamp").p
        half = w.scene.object("clamp").size_m[0] / 2
        np.testing.assert_allclose(np.linalg.norm(c[0, :2] - clamp[:2]), half + 0.002, atol=0.003)


def test_the_dough_rests_with_its_built_footprint():
    """At rest the Play-Doh's footprint sides equal the built log's length and width within 4 mm (vertex radius
    included) and its ratio fails the square check."""
    with lab.make("shape_dough", seed=2) as w:
        v = w.verdict()
        np.testing.assert_allclose([v.metrics["side_a_m"], v.metrics["side_b_m"]], w.size[:2], atol=0.004)
        assert v.metrics["side_ratio"] > 1.9 and not v.success
        assert w.deformable_points()["play_doh"][:, 2].min() > 0.0


def test_the_beans_start_in_one_pile_outside_the_box():
    """Every bean starts on the table within 8 cm of the pile centre, nine in ten within 4.5 cm, none in the box."""
    with lab.make("sweeping", seed=3) as w:
        P = w.deformable_points()["coffee_beans"]
        assert 30 <= len(P) <= 60
        r = np.linalg.norm(P[:, :2] - w.pile_xy, axis=1)
        assert np.all(r < 0.08) and np.mean(r < 0.045) >= 0.9
        assert np.all(P[:, 2] > 0.0) and np.all(P[:, 2] < 0.02)
        assert w.verdict().metrics["fraction_inside"] == 0.0


# --- seeding ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("task", TASKS)
def test_worlds_are_seeded_and_deterministic(task):
    """The same seed builds the same scene and deformable state; another seed builds a different one."""
    a, b, c = lab.make(task, seed=5), lab.make(task, seed=5), lab.make(task, seed=6)
    try:
        assert a.scene == b.scene
        for name, pts in a.deformable_points().items():
            np.testing.assert_array_equal(pts, b.deformable_points()[name])
        assert a.scene != c.scene
    finally:
        for w in (a, b, c):
            w.close()


def test_executing_the_same_plan_twice_gives_the_same_rope():
    """Execution is deterministic: the naive plan on two fresh worlds of one seed ends with identical ropes."""
    ends = []
    for _ in range(2):
        with lab.make("shape_rope", seed=4) as w:
            w.execute(w.naive_plan())
            ends.append(w.centerline())
    np.testing.assert_array_equal(ends[0], ends[1])


# --- solvability ------------------------------------------------------------------------------------------
def _check(task: str, seed: int) -> None:
    with lab.make(task, seed=seed) as w:
        ref = w.execute(w.reference_solution())
        assert ref.verdict.success, f"{task} seed {seed}: reference failed: {ref.verdict.reason}"
    with lab.make(task, seed=seed) as w:
        naive = w.execute(w.naive_plan())
        assert not naive.verdict.success, f"{task} seed {seed}: naive plan succeeded: {naive.verdict.reason}"


@pytest.mark.parametrize("task", TASKS)
def test_the_reference_succeeds_and_the_naive_plan_fails_on_seed_0(task):
    """The scripted expert solves seed 0 of every deformable task; the naive plan does not."""
    _check(task, 0)


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(1, 10))
@pytest.mark.parametrize("task", TASKS)
def test_the_reference_succeeds_and_the_naive_plan_fails_on_seeds_1_to_9(task, seed):
    """The same on development seeds 1-9 (with seed 0 above: the ten-seed sweep)."""
    _check(task, seed)


def test_the_dough_rest_shape_ignores_rigid_motion_and_keeps_only_the_yield_strain():
    """A block that only turns and slides is not strained (its rest shape stays put); one squeezed by 40 % keeps
    all but the yield strain (the rest shape takes the plastic part), measured against the analytic strain."""
    from types import SimpleNamespace

    from simpact.core import geometry as geo
    from simpact.lab.tasks.shape_dough import plastic_rest_update

    X0 = np.array([[x, y, z] for x in (-0.04, 0.04) for y in (-0.02, 0.02) for z in (0.0, 0.03)]) + [0.5, 0.0, 0.0]
    m = SimpleNamespace(flex_node0=X0.copy())
    R = geo.rpy_to_matrix(0.0, 0.0, 0.6)
    turned = (X0 - X0.mean(0)) @ R.T + X0.mean(0) + [0.02, -0.01, 0.0]
    assert plastic_rest_update(m, 0, 8, turned, 0.02) < 1e-12
    np.testing.assert_array_equal(m.flex_node0, X0)
    squeezed = X0.copy()
    squeezed[:, 0] = 0.5 + 0.6 * (X0[:, 0] - 0.5)
    eps = plastic_rest_update(m, 0, 8, squeezed, 0.02)
    A = X0 - X0.mean(0)
    np.testing.assert_allclose(eps, np.max(0.4 * np.abs(A[:, 0]) / np.linalg.norm(A, axis=1)), rtol=1e-9)
    left = np.max(np.linalg.norm(squeezed - m.flex_node0, axis=1) / np.linalg.norm(A, axis=1))
    np.testing.assert_allclose(left, 0.02, rtol=1e-6)
