"""Success checks of the rigid task worlds on hand-built states, at and around their thresholds: on a world's own
MuJoCo state, and as pure functions of a state value."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from simpact import lab
from simpact.core import geometry as geo
from simpact.core.types import Pose
from simpact.lab.tasks import avoid_obstacle as avoid
from simpact.lab.tasks import bowl_stacking as bowl
from simpact.lab.tasks import non_toppling_push as push
from simpact.lab.tasks import pivoting as pivot
from simpact.lab.tasks._poses import set_free_pose
from simpact.lab.tasks.avoid_obstacle import TARGET_UV, table_point


def _park_gripper(w):
    """Move the hand far above the table so it touches nothing."""
    ix = w.index
    w.data.qpos[ix.hand_qpos : ix.hand_qpos + 3] = (0.3, 0.0, 0.45)


# --- bowl stacking ---------------------------------------------------------------------------------------
def _bowl_state(w, dxy=0.0, tilt_deg=0.0, lift=0.012):
    blue = w.object_pose("blue_bowl").p
    hp, hb = w.scene.object("pink_bowl").size_m[2], w.scene.object("blue_bowl").size_m[2]
    q = geo.rpy_to_quat(np.radians(tilt_deg), 0.0, 0.0)
    centre = blue + np.array([dxy, 0.0, 0.0])
    centre[2] = blue[2] - hb / 2 + lift + hp / 2 * np.cos(np.radians(tilt_deg))
    _park_gripper(w)
    set_free_pose(w, "pink_bowl", centre, q)


@pytest.mark.parametrize("dxy_frac, ok", [(0.0, True), (0.98, True), (1.02, False)])
def test_bowl_inside_depends_on_the_blue_rim_radius(dxy_frac, ok):
    """The pink bowl's centre must lie within the blue bowl's rim radius in xy."""
    with lab.make("bowl_stacking", 0) as w:
        _bowl_state(w, dxy=dxy_frac * w.scene.object("blue_bowl").size_m[0] / 2)
        assert w.verdict().success is ok, w.verdict().reason


@pytest.mark.parametrize("tilt, ok", [(24.0, True), (26.0, False)])
def test_bowl_tilt_threshold_is_25_degrees(tilt, ok):
    """A pink bowl tilted past 25 degrees does not lie stably inside."""
    with lab.make("bowl_stacking", 0) as w:
        _bowl_state(w, tilt_deg=tilt)
        assert w.verdict().success is ok, w.verdict().reason


def test_bowl_must_be_inside_not_below_or_above():
    """Pink bottom below the blue bottom, or above the blue rim, fails."""
    with lab.make("bowl_stacking", 0) as w:
        hb = w.scene.object("blue_bowl").size_m[2]
        _bowl_state(w, lift=-0.002)
        assert not w.verdict().success
        _bowl_state(w, lift=hb + 0.005)
        assert "above the blue bowl's rim" in w.verdict().reason


def test_bowl_must_be_at_rest():
    """A pink bowl still moving faster than 2 cm/s is not yet stacked."""
    with lab.make("bowl_stacking", 0) as w:
        _bowl_state(w)
        va = w.index.object_qvel["pink_bowl"]
        w.data.qvel[va] = 0.03
        assert "still moving" in w.verdict().reason


# --- pivoting --------------------------------------------------------------------------------------------
def _lean(w, from_vertical_deg: float, penetration=0.002):
    """Lean the red box toward +x against a brown box set square at the origin of x, its foot on the table."""
    Hb = w.scene.object("brown_box").size_m[2]
    D = w.scene.object("brown_box").size_m[0]
    set_free_pose(w, "brown_box", (0.6 + D / 2, 0.0, Hb / 2), (1.0, 0.0, 0.0, 0.0))
    d = np.radians(from_vertical_deg)
    q = geo.rpy_to_quat(0.0, -(np.pi / 2 - d), 0.0)  # body x (long axis) -> (sin d, 0, cos d)
    R = geo.quat_to_matrix(q)
    half = np.asarray(w.scene.object("red_box").size_m) / 2
    C = (np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)]) * half) @ R.T
    # The corner that reaches furthest toward +x below the brown box's top touches its face.
    below = C[:, 2] - C[:, 2].min() <= Hb
    x = 0.6 + penetration - C[below, 0].max()
    _park_gripper(w)
    set_free_pose(w, "red_box", (x, 0.0, -C[:, 2].min()), q)


@pytest.mark.parametrize("angle, ok", [(12.0, True), (19.0, True), (21.0, False), (60.0, False)])
def test_pivot_vertical_tolerance_is_20_degrees(angle, ok):
    """Leaning against the support counts as vertical up to 20 degrees from the vertical."""
    with lab.make("pivoting", 0) as w:
        _lean(w, angle)
        v = w.verdict()
        assert v.success is ok, v.reason


def test_pivot_requires_touching_the_support():
    """A box standing vertical 1 cm away from the brown box does not lean against it."""
    with lab.make("pivoting", 0) as w:
        _lean(w, 0.0, penetration=-0.01)
        assert "does not lean" in w.verdict().reason


def test_pivot_flat_box_fails():
    """The initial state (lying flat) fails."""
    with lab.make("pivoting", 0) as w:
        v = w.verdict()
        assert not v.success and v.metrics["long_axis_from_vertical_deg"] > 85


# --- avoid obstacle --------------------------------------------------------------------------------------
def _bottle_at_pixel(w, u, v, tilt_deg=0.0):
    h = w.scene.object("orange_bottle").size_m[2]
    base = table_point(w.camera, u, v)
    q = geo.rpy_to_quat(np.radians(tilt_deg), 0.0, 0.0)
    _park_gripper(w)
    set_free_pose(w, "orange_bottle", base + geo.quat_to_matrix(q)[:, 2] * h / 2, q)


@pytest.mark.parametrize("du, dv, ok", [(2, 2, True), (-2, 2, False), (2, -2, False)])
def test_avoid_target_is_the_inset_bottom_right_quadrant(du, dv, ok):
    """The bottle's base must project inside u >= 360 and v >= 280 (just inside passes, just outside fails)."""
    (u0, _), (v0, _) = TARGET_UV
    with lab.make("avoid_obstacle", 0) as w:
        _bottle_at_pixel(w, u0 + du, v0 + dv)
        v = w.verdict()
        assert v.success is ok, v.reason
        if ok:
            np.testing.assert_allclose([v.metrics["u_px"], v.metrics["v_px"]], [u0 + du, v0 + dv], atol=0.05)


def test_avoid_fails_after_any_contact_with_the_box():
    """A bottle in the target that touched the box during execution fails."""
    with lab.make("avoid_obstacle", 0) as w:
        _bottle_at_pixel(w, 480, 360)
        assert w.verdict().success
        w._contacts["orange_bottle|box"] = True
        assert "touched the box" in w.verdict().reason


def test_avoid_fails_when_toppled_or_box_moved():
    """A bottle tilted past 15 degrees, or a box moved more than 1 cm, fails."""
    with lab.make("avoid_obstacle", 0) as w:
        _bottle_at_pixel(w, 480, 360, tilt_deg=16.0)
        assert "toppled" in w.verdict().reason
        _bottle_at_pixel(w, 480, 360)
        box = w.object_pose("box")
        set_free_pose(w, "box", box.p + [0.012, 0, 0], box.q)
        assert "box was moved" in w.verdict().reason


# --- the checks as pure functions of a state ---------------------------------------------------------------
def _upright(x: float, y: float = 0.0, z: float = 0.1, roll_deg: float = 0.0) -> Pose:
    return Pose(position=(x, y, z), quat_wxyz=tuple(geo.rpy_to_quat(np.radians(roll_deg), 0.0, 0.0)))


@pytest.mark.parametrize("dx, roll, reason", [(0.019, 0.0, "upright"), (0.021, 0.0, "past"), (0.0, 16.0, "toppled")])
def test_the_push_check_is_a_function_of_the_cartons_poses_alone(dx, roll, reason):
    """Within 2 cm of the row's mean x and tilted at most 15 degrees passes; the metrics are the measured ones."""
    state = push.PushState(_upright(0.55 + dx, roll_deg=roll), (0.54, 0.55, 0.56))
    v = push.verdict_of(state)
    assert v.success is (reason == "upright") and reason in v.reason
    np.testing.assert_allclose([v.metrics["alignment_error_m"], v.metrics["tilt_deg"]], [dx, roll], atol=1e-9)


def test_a_pink_bowl_inside_but_held_or_moving_is_not_stacked():
    """The rest and release conditions come after the geometric ones, with the blue bowl's rim radius reported."""
    pink, blue = _upright(0.5, z=0.04), _upright(0.5, z=0.03)
    sizes = ((0.13, 0.13, 0.06), (0.16, 0.16, 0.065))
    assert bowl.verdict_of(bowl.BowlState(pink, blue, 0.0, 0.0, False), *sizes).success
    assert "still holds" in bowl.verdict_of(bowl.BowlState(pink, blue, 0.0, 0.0, True), *sizes).reason
    v = bowl.verdict_of(bowl.BowlState(pink, blue, 0.03, 0.0, False), *sizes)
    assert "still moving" in v.reason and v.metrics["blue_rim_radius_m"] == pytest.approx(0.08)


def test_a_red_box_standing_on_its_end_has_its_foot_on_the_table():
    """Long axis vertical with its centre at half its length: 0 degrees from vertical and the foot at z = 0."""
    size = (0.15, 0.075, 0.024)
    q = tuple(geo.rpy_to_quat(0.0, -np.pi / 2, 0.0))  # body x (the long axis) -> world z
    state = pivot.PivotState(Pose(position=(0.5, 0.0, 0.075), quat_wxyz=q), True, False, 0.0, 0.0)
    v = pivot.verdict_of(state, size)
    assert v.success, v.reason
    np.testing.assert_allclose([v.metrics["long_axis_from_vertical_deg"], v.metrics["foot_z_m"]], 0.0, atol=1e-6)
    assert "does not lean" in pivot.verdict_of(dataclasses.replace(state, touches_brown_box=False), size).reason


def test_the_avoid_check_reads_contact_during_the_execution_before_anything_else():
    """A bottle standing in the target fails once it touched the box, and a box pushed 1.2 cm fails too."""
    with lab.make("avoid_obstacle", 0) as w:
        camera, h = w.camera, w.scene.object("orange_bottle").size_m[2]
    base = table_point(camera, 480, 360)
    bottle = Pose(position=tuple(base + [0.0, 0.0, h / 2]))
    start = (0.5, 0.1)
    ok = avoid.AvoidState(bottle, start, False)
    assert avoid.verdict_of(ok, camera, h, start).success
    assert "touched the box" in avoid.verdict_of(dataclasses.replace(ok, touched_box=True), camera, h, start).reason
    moved = dataclasses.replace(ok, box_xy_m=(0.512, 0.1))
    assert "box was moved 1.2 cm" in avoid.verdict_of(moved, camera, h, start).reason
