"""The projective-dynamics rope: inextensibility, grasping, energy, determinism, snapshots, divergence."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from simpact.core.scene import DOWNWARD_QUAT_WXYZ, DeformableObject, Material, RigidObject, SceneSpec
from simpact.core.types import Pose, Waypoint
from simpact.sim.protocol import RecordOptions, Simulator
from simpact.sim.rope import RopeConfig, RopeSimulator
from simpact.sim.rope.model import RopeModel

R = 0.005
NO_SHOTS = RecordOptions(screenshots=False)


def _rope(name="rope", n=40, length=0.6, z=R, x0=0.3, y=0.0, young=1e6) -> DeformableObject:
    pts = np.stack([np.linspace(x0, x0 + length, n), np.full(n, y), np.full(n, z)], axis=1)
    mat = Material(model="rope", youngs_modulus_pa=young, density_kg_m3=1100.0, friction=0.6)
    return DeformableObject(name=name, solver="pd", particles_m=tuple(map(tuple, pts)), radius_m=R, material=mat)


def _scene(*ropes, objects=()) -> SceneSpec:
    return SceneSpec(deformables=ropes or (_rope(),), objects=objects)


def _wp(p, width, dur) -> Waypoint:
    return Waypoint(
        pose=Pose(position=tuple(float(v) for v in p), quat_wxyz=DOWNWARD_QUAT_WXYZ),
        gripper_width_m=width,
        duration_s=dur,
    )


def _grasp_end(end, lift=0.01) -> list[Waypoint]:
    """Approach the rope end from above, descend, close the jaws on it."""
    return [
        _wp(end + [0, 0, 0.08], 0.1, 0.6),
        _wp(end + [0, 0, lift], 0.1, 0.6),
        _wp(end + [0, 0, lift], 0.0, 0.3),
    ]


def _length(P) -> float:
    return float(np.sum(np.linalg.norm(np.diff(P, axis=0), axis=1)))


def test_rope_simulator_satisfies_the_simulator_protocol():
    """RopeSimulator is a Simulator and its state and the simulator itself pickle."""
    sim = RopeSimulator(_scene())
    assert isinstance(sim, Simulator)
    s = pickle.loads(pickle.dumps(sim.initial_state()))
    np.testing.assert_array_equal(s.x_m, sim.initial_state().x_m)
    pickle.loads(pickle.dumps(sim))


def test_global_matrix_matches_a_dense_assembly_of_the_constraint_energies():
    """The banded system equals M/h^2 + sum w A^T A assembled densely from the stretch and bending stencils."""
    model = RopeModel.from_deformables((_rope(n=6), _rope(name="b", n=5, y=0.2)))
    h, n = 0.004, model.n
    Q = np.diag(model.mass_kg / h**2)
    for e in range(n - 1):
        a = np.zeros(n)
        a[e], a[e + 1] = -1, 1
        Q += model.w_stretch[e] * np.outer(a, a)
    for b in range(n - 2):
        a = np.zeros(n)
        a[b : b + 3] = (1, -2, 1)
        Q += model.w_bend[b] * np.outer(a, a)
    ab = model.system_bands(h)
    dense = (
        np.diag(ab[0])
        + np.diag(ab[1, :-1], -1)
        + np.diag(ab[1, :-1], 1)
        + np.diag(ab[2, :-2], -2)
        + np.diag(ab[2, :-2], 2)
    )
    np.testing.assert_allclose(dense, Q, rtol=1e-12, atol=1e-9)
    assert model.w_stretch[5] == 0.0 and model.w_bend[4] == 0.0 and model.w_bend[5] == 0.0  # no coupling across ropes


def test_rope_mass_follows_density_and_radius():
    """Total particle mass equals density * pi r^2 * centreline length."""
    rope = _rope()
    model = RopeModel.from_deformables((rope,))
    np.testing.assert_allclose(model.mass_kg.sum(), 1100.0 * np.pi * R**2 * 0.6, rtol=1e-12)


def test_free_fall_matches_implicit_euler_exactly():
    """Far above the table with no damping the rope translates as implicit Euler free fall z_k = z0 - g h^2 k(k+1)/2."""
    sim = RopeSimulator(_scene(_rope(z=0.8)), RopeConfig(damping_per_s=0.0, settle_s=0.0, dt_s=0.004))
    ro = sim.rollout(sim.initial_state(), [_wp([0.3, -0.3, 0.3], 0.1, 0.2)], NO_SHOTS)
    k = 50
    expect = 0.8 - 9.81 * 0.004**2 * k * (k + 1) / 2
    np.testing.assert_allclose(ro.final_state.x_m[:, 2], expect, atol=1e-9)
    np.testing.assert_allclose(expect, 0.8 - 0.5 * 9.81 * 0.2**2, atol=0.005)  # and the continuous law


def test_length_is_preserved_when_the_rope_hangs_from_a_grasped_end():
    """A rope lifted by one end and hanging under gravity keeps its length within 2 %."""
    sim = RopeSimulator(_scene())
    end = sim.initial_state().x_m[-1]
    ro = sim.rollout(sim.initial_state(), _grasp_end(end) + [_wp(end + [0, 0, 0.7], 0.0, 2.0)], NO_SHOTS)
    assert ro.ok, ro.failure
    P = ro.final_state.x_m
    assert P[:, 2].min() > 0.05  # really hanging
    np.testing.assert_allclose(_length(P), 0.6, rtol=0.02)


def test_rope_dragged_by_one_end_follows_and_keeps_its_length():
    """Dragging the grasped end across the table: the end stays at the TCP and the rope stays within 2 % length."""
    sim = RopeSimulator(_scene())
    end = sim.initial_state().x_m[-1]
    target = end + [0.0, 0.25, 0.01]
    ro = sim.rollout(sim.initial_state(), _grasp_end(end) + [_wp(target, 0.0, 2.0)], NO_SHOTS)
    assert ro.ok, ro.failure
    P = ro.final_state.x_m
    np.testing.assert_allclose(P[-1, :2], target[:2], atol=0.01)
    np.testing.assert_allclose(_length(P), 0.6, rtol=0.02)
    assert P[:, 2].min() >= R - 1e-9  # never below the table
    assert np.linalg.norm(P[0] - sim.initial_state().x_m[0]) > 0.02  # the far end was pulled along


def test_grasped_end_lifts_off_the_table_and_drops_when_released():
    """Closing the jaws on the end attaches it (it rises with the gripper); opening releases it back to the table."""
    sim = RopeSimulator(_scene(), RopeConfig(settle_s=0.8))
    end = sim.initial_state().x_m[-1]
    up = end + [0, 0, 0.15]
    ro = sim.rollout(sim.initial_state(), _grasp_end(end) + [_wp(up, 0.0, 1.0), _wp(up, 0.1, 0.3)], NO_SHOTS)
    assert ro.ok, ro.failure
    lifted = ro.snapshots[3].objects["rope"].particles_m
    assert lifted[-1, 2] > 0.1
    dropped = ro.final.objects["rope"].particles_m
    np.testing.assert_allclose(dropped[:, 2], R, atol=0.002)
    assert not ro.final_state.attached.any()


def test_open_jaws_passing_over_the_rope_do_not_grasp_it():
    """Grasping needs the jaws to close: an open gripper touching the rope attaches nothing."""
    sim = RopeSimulator(_scene())
    end = sim.initial_state().x_m[-1]
    ro = sim.rollout(
        sim.initial_state(), [_wp(end + [0, 0, 0.01], 0.1, 0.5), _wp(end + [0, 0, 0.2], 0.1, 0.5)], NO_SHOTS
    )
    assert ro.ok and not ro.final_state.attached.any()
    assert ro.final_state.x_m[:, 2].max() < 0.02


def test_energy_does_not_grow_while_the_rope_falls_onto_the_table_and_rests():
    """With no input, kinetic + gravitational + elastic energy is non-increasing (1 mJ tolerance) and ends at rest."""
    pts = _rope(z=0.08).points
    pts[:, 1] = 0.02 * np.sin(np.linspace(0, 3 * np.pi, len(pts)))  # a wiggle, so bending is exercised
    rope = DeformableObject(
        name="rope",
        solver="pd",
        particles_m=tuple(map(tuple, pts)),
        radius_m=R,
        material=Material(model="rope", youngs_modulus_pa=1e6, friction=0.6),
    )
    sim = RopeSimulator(_scene(rope), RopeConfig(settle_s=0.0))
    far = [0.3, -0.35, 0.4]
    s0 = sim.initial_state()
    s0 = type(s0)(**{**s0.__dict__, "gripper_pos_m": np.array(far)})
    ro = sim.rollout(s0, [_wp(far, 0.1, 1.5)], RecordOptions(screenshots=False, trajectory=True, trajectory_every=5))
    assert ro.ok, ro.failure
    n = sim.model.n
    energies = [
        sim.energy(sim.with_state(s0, row[: 3 * n].reshape(n, 3), row[3 * n :].reshape(n, 3)))["total_j"]
        for row in ro.trajectory
    ]
    energies = [sim.energy(s0)["total_j"]] + energies
    assert np.all(np.diff(energies) <= 1e-3), np.max(np.diff(energies))
    assert sim.energy(ro.final_state)["kinetic_j"] < 1e-5


def test_two_rollouts_from_the_same_state_are_identical():
    """Seeded determinism: the same state and waypoints give bit-identical particles."""
    sim = RopeSimulator(_scene())
    end = sim.initial_state().x_m[-1]
    plan = _grasp_end(end) + [_wp(end + [-0.1, 0.2, 0.05], 0.0, 1.0)]
    a = sim.rollout(sim.initial_state(), plan, NO_SHOTS)
    b = RopeSimulator(_scene()).rollout(sim.initial_state(), plan, NO_SHOTS)
    np.testing.assert_array_equal(a.final_state.x_m, b.final_state.x_m)
    np.testing.assert_array_equal(a.final_state.v_m_s, b.final_state.v_m_s)


def test_continuing_from_a_final_state_equals_one_long_rollout():
    """State save and restore: two rollouts chained through final_state match a single rollout of both plans."""
    cfg = RopeConfig(settle_s=0.0)
    sim = RopeSimulator(_scene(), cfg)
    end = sim.initial_state().x_m[-1]
    first, second = _grasp_end(end), [_wp(end + [-0.1, 0.2, 0.05], 0.0, 1.0)]
    whole = sim.rollout(sim.initial_state(), first + second, NO_SHOTS)
    mid = pickle.loads(pickle.dumps(sim.rollout(sim.initial_state(), first, NO_SHOTS).final_state))
    chained = sim.rollout(mid, second, NO_SHOTS)
    np.testing.assert_allclose(chained.final_state.x_m, whole.final_state.x_m, atol=1e-9)


def test_snapshots_have_the_rollout_context_format():
    """One snapshot per waypoint; the rope is a deformable ObjectSnapshot with keypoints and a bbox."""
    box = RigidObject(name="block", shape="box", size_m=(0.05, 0.05, 0.05), pose=Pose(position=(0.5, 0.2, 0.025)))
    sim = RopeSimulator(_scene(_rope(), objects=(box,)))
    end = sim.initial_state().x_m[-1]
    plan = _grasp_end(end)
    ro = sim.rollout(sim.initial_state(), plan, NO_SHOTS)
    assert [s.waypoint_index for s in ro.snapshots] == [0, 1, 2] and ro.initial.waypoint_index == -1
    snap = ro.final.objects["rope"]
    assert snap.kind == "deformable" and snap.keypoints_m.ndim == 2 and snap.keypoints_m.shape[1] == 3
    assert np.all(snap.bbox_min_m <= snap.particles_m.min(axis=0)) and np.all(
        snap.bbox_max_m >= snap.particles_m.max(axis=0)
    )
    ctx = ro.final.to_context()
    assert set(ctx["objects"]["rope"]) == {"position", "keypoints", "bbox", "centerline"}
    assert ctx["objects"]["block"]["orientation"] == [1.0, 0.0, 0.0, 0.0]
    np.testing.assert_allclose(ro.final.gripper_position_m, plan[-1].pose.p, atol=1e-9)
    assert ro.final.gripper_width_m == 0.0 and ro.solver == "pd_rope"


def test_rope_pushed_into_a_box_obstacle_stays_outside_it():
    """A box-shaped rigid object is a static obstacle: dragged against it, no particle enters the box."""
    box = RigidObject(name="block", shape="box", size_m=(0.06, 0.06, 0.06), pose=Pose(position=(0.75, 0.12, 0.03)))
    sim = RopeSimulator(_scene(_rope(), objects=(box,)))
    end = sim.initial_state().x_m[-1]
    ro = sim.rollout(sim.initial_state(), _grasp_end(end) + [_wp(end + [-0.05, 0.25, 0.01], 0.0, 1.5)], NO_SHOTS)
    assert ro.ok, ro.failure
    local = np.abs(ro.final_state.x_m - box.pose.p)
    inside = np.all(local < 0.03 + R - 1e-3, axis=1)
    assert not inside.any()


def test_two_ropes_in_one_scene_move_independently():
    """Grasping one rope leaves the other one where it lies."""
    sim = RopeSimulator(_scene(_rope("a", y=0.0), _rope("b", y=0.2)))
    end = sim.rope_points(sim.initial_state(), "a")[-1]
    ro = sim.rollout(sim.initial_state(), _grasp_end(end) + [_wp(end + [0, 0, 0.2], 0.0, 1.0)], NO_SHOTS)
    assert ro.ok, ro.failure
    np.testing.assert_allclose(
        sim.rope_points(ro.final_state, "b"), sim.rope_points(sim.initial_state(), "b"), atol=1e-6
    )
    assert sim.rope_points(ro.final_state, "a")[-1, 2] > 0.15


def test_nan_in_the_state_gives_a_failed_rollout_not_an_exception():
    """A NaN particle stops the rollout with ok=False, a reason, and the last good state."""
    sim = RopeSimulator(_scene())
    s = sim.initial_state()
    x = s.x_m.copy()
    x[3, 0] = np.nan
    ro = sim.rollout(sim.with_state(s, x_m=x), [_wp([0.3, 0, 0.2], 0.1, 0.5)], NO_SHOTS)
    assert not ro.ok and "NaN" in ro.failure
    assert ro.snapshots == () and np.isnan(ro.final_state.x_m).any()  # nothing good after the start


def test_runaway_speed_gives_a_failed_rollout():
    """Particles launched at absurd speed are reported as a divergence."""
    sim = RopeSimulator(_scene())
    s = sim.initial_state()
    ro = sim.rollout(sim.with_state(s, v_m_s=np.full_like(s.x_m, 100.0)), [_wp([0.3, 0, 0.2], 0.1, 0.5)], NO_SHOTS)
    assert not ro.ok and "m/s" in ro.failure


def test_a_rope_without_stretch_stiffness_fails_on_overstretch_with_the_good_snapshots_kept():
    """An absurdly soft rope lifted by its end stretches past 1.5x: ok=False, earlier snapshots kept."""
    sim = RopeSimulator(_scene(), RopeConfig(stretch_scale=1e-7))
    end = sim.initial_state().x_m[-1]
    ro = sim.rollout(sim.initial_state(), _grasp_end(end) + [_wp(end + [0, 0, 0.5], 0.0, 1.0)], NO_SHOTS)
    assert not ro.ok and "stretched" in ro.failure
    assert len(ro.snapshots) == 3
    assert np.isfinite(ro.final_state.x_m).all()


def test_rope_config_rejects_unknown_options():
    """RopeConfig is closed: a typo fails loudly."""
    with pytest.raises(ValueError):
        RopeConfig(iteratons=5)


def test_dense_gain_and_banded_solve_paths_agree(monkeypatch):
    """The small-rope dense-gain global step gives the same trajectory as the banded solve per iteration."""
    import simpact.sim.rope.model as model_mod

    end = _rope().points[-1]
    plan = _grasp_end(end) + [_wp(end + [-0.1, 0.2, 0.05], 0.0, 0.8)]
    dense = RopeSimulator(_scene())
    assert dense._stepper.free_solver.gain is not None
    a = dense.rollout(dense.initial_state(), plan, NO_SHOTS)
    monkeypatch.setattr(model_mod, "DENSE_GAIN_MAX_PARTICLES", 0)
    banded = RopeSimulator(_scene())
    assert banded._stepper.free_solver.gain is None
    b = banded.rollout(banded.initial_state(), plan, NO_SHOTS)
    np.testing.assert_allclose(a.final_state.x_m, b.final_state.x_m, atol=1e-8)


def test_screenshots_draw_the_rope_from_the_scene_camera():
    """With screenshots on, every snapshot carries an RGB image in which the orange rope is visible."""
    from simpact.errors import RenderError

    sim = RopeSimulator(_scene())
    end = sim.initial_state().x_m[-1]
    try:
        ro = sim.rollout(sim.initial_state(), _grasp_end(end)[:1], RecordOptions(width=160, height=120))
    except RenderError as exc:
        pytest.skip(f"no offscreen GL here: {exc}")
    finally:
        sim.close()
    img = ro.final.screenshot
    assert img.shape == (120, 160, 3) and img.dtype == np.uint8
    r, g, b = (img[..., i].astype(int) for i in range(3))
    assert np.count_nonzero((r > 150) & (r - b > 80) & (g > 60)) > 20  # rope-coloured pixels (0.9, 0.5, 0.2)
