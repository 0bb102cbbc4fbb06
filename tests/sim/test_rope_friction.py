"""Coulomb friction of the projective-dynamics rope with the table, inside the solve, and ropes held by the weight
of an object resting on them (docs/rope.md, "Friction" and "Held under an object"), against closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from simpact.core.scene import (
    DOWNWARD_QUAT_WXYZ,
    DeformableObject,
    GripperSpec,
    Material,
    RigidObject,
    SceneSpec,
)
from simpact.core.types import Pose, Waypoint
from simpact.sim.protocol import RecordOptions
from simpact.sim.rope import RopeConfig, RopeSimulator

G = 9.81
NO_SHOTS = RecordOptions(screenshots=False)
AWAY = GripperSpec(start=Pose(position=(0.6, 0.35, 0.3), quat_wxyz=DOWNWARD_QUAT_WXYZ))
FREE = RopeConfig(damping_per_s=0.0, settle_s=0.0)  # undamped: the closed forms hold


def _rope(points, mu: float, E: float = 1e6, radius: float = 0.0045, density: float = 1100.0, **kw) -> DeformableObject:
    mat = Material(model="rope", youngs_modulus_pa=E, density_kg_m3=density, friction=mu, **kw)
    return DeformableObject(
        name="rope", solver="pd", particles_m=tuple(map(tuple, points)), radius_m=radius, material=mat
    )


def _hold(seconds: float, gripper: GripperSpec = AWAY) -> list[Waypoint]:
    return [Waypoint(pose=gripper.start, gripper_width_m=gripper.start_width_m, duration_s=seconds)]


def u_points(spacing=0.0125, leg=0.15, bend_radius=0.06, r=0.0045) -> np.ndarray:
    """(N, 3) a U on the table: two 15 cm legs along x joined by a half circle of radius 6 cm."""
    arc = np.pi * bend_radius
    out = []
    for s in np.arange(0.0, 2 * leg + arc + 1e-9, spacing):
        if s < leg:
            out.append((0.35 + leg - s, bend_radius))
        elif s < leg + arc:
            a = (s - leg) / bend_radius
            out.append((0.35 - bend_radius * np.sin(a), bend_radius * np.cos(a)))
        else:
            out.append((0.35 + s - leg - arc, -bend_radius))
    P = np.array(out)
    return np.column_stack([P, np.full(len(P), r)])


def released_u_drift_m(mu: float, seconds: float = 2.0, **mat) -> np.ndarray:
    """Per-particle displacement (N,) of a U released at rest on the table after ``seconds``."""
    X = u_points()
    sim = RopeSimulator(SceneSpec(deformables=(_rope(X, mu, **{"E": 1e5, **mat}),), gripper=AWAY))
    r = sim.rollout(sim.initial_state(), _hold(seconds), NO_SHOTS)
    assert r.ok, r.failure
    return np.linalg.norm(sim.rope_points(r.final_state, "rope") - X, axis=1)


def test_a_rope_released_in_a_u_on_a_grippy_table_stays_put_and_on_a_slippery_one_relaxes():
    """A soft rope (E 100 kPa, r 4.5 mm) released in a U: with mu 0.8 no particle moves 2 mm in 2 s; with mu 0.05
    its bending straightens the U (some particle moves over 5 mm)."""
    grippy, slippery = released_u_drift_m(0.8), released_u_drift_m(0.05)
    assert grippy.max() < 0.002, f"{grippy.max() * 1e3:.2f} mm"
    assert slippery.max() > 0.005, f"{slippery.max() * 1e3:.2f} mm"


def _slope_scene(mu: float, tilt_deg: float, holder_kg: float | None = None, along_x: bool = False) -> SceneSpec:
    """A straight 30 cm rope on a table tilted by ``tilt_deg`` (gravity tilted, downhill +x), lying across the
    slope or, with ``along_x``, down it with an optional block resting on its uphill end."""
    th = math.radians(tilt_deg)
    n = 31
    s = np.linspace(0.0, 0.3, n)
    P = (
        np.stack([0.35 + s, np.zeros(n), np.full(n, 0.005)], 1)
        if along_x
        else np.stack([np.full(n, 0.5), s - 0.15, np.full(n, 0.005)], 1)
    )
    objs = ()
    if holder_kg is not None:  # covers the first 1.5 cm of the rope (two particles), resting on the table
        objs = (
            RigidObject(
                name="block",
                shape="box",
                size_m=(0.03, 0.06, 0.04),
                pose=Pose(position=(0.35, 0.0, 0.02)),
                mass_kg=holder_kg,
                friction=0.8,
            ),
        )
    return SceneSpec(
        deformables=(_rope(P, mu, radius=0.005),),
        objects=objs,
        gripper=AWAY,
        gravity_m_s2=(G * math.sin(th), 0.0, -G * math.cos(th)),
    )


def _slope_slide_m(mu: float, tilt_deg: float, seconds: float, **kw) -> np.ndarray:
    scene = _slope_scene(mu, tilt_deg, **kw)
    sim = RopeSimulator(scene, FREE)
    r = sim.rollout(sim.initial_state(), _hold(seconds), NO_SHOTS)
    assert r.ok, r.failure
    return sim.rope_points(r.final_state, "rope")[:, 0] - scene.deformables[0].points[:, 0]


@pytest.mark.parametrize("mu", [0.2, 0.6])
def test_a_rope_on_a_slope_starts_sliding_at_the_arctangent_of_its_friction(mu):
    """The tilt at which a rope across the slope first slides 1 mm in 0.5 s (bisection to 0.1 deg) is atan(mu)
    within 1 deg."""
    lo, hi = 0.0, 45.0
    while hi - lo > 0.1:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if _slope_slide_m(mu, mid, 0.5).mean() > 0.001 else (mid, hi)
    assert abs(hi - math.degrees(math.atan(mu))) < 1.0, f"slides from {hi:.2f} deg"


def test_a_rope_sliding_down_a_slope_follows_coulombs_kinetic_law():
    """On a 30 deg slope with mu 0.3 the rope slides g (sin - mu cos) t^2 / 2 in 0.5 s (rtol 5 %)."""
    th = math.radians(30.0)
    expect = 0.5 * G * (math.sin(th) - 0.3 * math.cos(th)) * 0.5**2
    np.testing.assert_allclose(_slope_slide_m(0.3, 30.0, 0.5).mean(), expect, rtol=0.05)


def _holder_threshold_kg(mu_rope: float, tilt_deg: float, mu_block: float = 0.8) -> float:
    """The block mass that just holds a rope of mass M down a slope steeper than atan(mu) by its uphill end:
    M (g_t - mu g_n) = (mu + min(mu, mu_block)) m g_n, the block pressing on the table and gripping from above."""
    scene = _slope_scene(mu_rope, tilt_deg, along_x=True)
    sim = RopeSimulator(scene)
    M = float(sim.model.mass_kg.sum())
    th = math.radians(tilt_deg)
    return M * G * (math.sin(th) - mu_rope * math.cos(th)) / ((mu_rope + min(mu_rope, mu_block)) * G * math.cos(th))


@pytest.mark.parametrize(("factor", "holds"), [(1.5, True), (0.5, False)])
def test_a_block_resting_on_a_rope_holds_it_by_its_weight_and_friction(factor, holds):
    """A rope down a 40 deg slope (mu 0.05, it slides on its own) under a block at its uphill end: a block 1.5x the
    Coulomb threshold mass holds it (no particle moves 3 mm in 0.5 s), one of half that mass lets it slide (> 5 cm)."""
    m_star = _holder_threshold_kg(0.05, 40.0)
    assert 0.1 < m_star < 1.0  # a plausible block for a 30 cm rope of 5 mm radius (0.21 kg)
    moved = _slope_slide_m(0.05, 40.0, 0.5, holder_kg=factor * m_star, along_x=True)
    if holds:
        assert np.abs(moved).max() < 0.003, f"{np.abs(moved).max() * 1e3:.2f} mm"
    else:
        assert moved.min() > 0.05, f"{moved.min() * 1e3:.1f} mm"


def _shape_rope_like(holder_name: str, fixed: bool, holder_kg: float = 2.0) -> SceneSpec:
    """shape_rope's layout: a 50 cm, 9 mm rope on the table whose end runs 6 mm under a 6 x 8 x 4.5 cm block."""
    n = 42
    s = np.linspace(0.0, 0.5, n)
    P = np.stack([0.25 + s, 0.05 * np.sin(np.pi * s / 0.5) * 0.3, np.full(n, 0.0045)], 1)
    block = RigidObject(
        name=holder_name,
        shape="box",
        size_m=(0.06, 0.08, 0.045),
        pose=Pose(position=(0.25 - 0.03 + 0.006, 0.0, 0.0225)),
        mass_kg=holder_kg,
        friction=0.8,
        fixed=fixed,
        rgba=(0.35, 0.36, 0.38, 1.0),
    )
    grip = GripperSpec(start=Pose(position=(0.7, 0.0, 0.2), quat_wxyz=DOWNWARD_QUAT_WXYZ), start_width_m=0.08)
    return SceneSpec(deformables=(_rope(P, 0.5),), objects=(block,), gripper=grip)


def _drag_free_end(scene: SceneSpec) -> np.ndarray:
    """Grab the free end, lift it 3 cm, carry it 25 cm sideways and 15 cm back, lay it down, let go."""
    end = scene.deformables[0].points[-1]

    def wp(p, w, d):
        return Waypoint(
            pose=Pose(position=tuple(float(v) for v in p), quat_wxyz=DOWNWARD_QUAT_WXYZ),
            gripper_width_m=w,
            duration_s=d,
        )

    g = end + [0, 0, 0.008]
    plan = [
        wp(end + [0, 0, 0.06], 0.08, 0.5),
        wp(g, 0.08, 0.5),
        wp(g, 0.0, 0.3),
        wp(g + [0, 0, 0.03], 0.0, 0.4),
        wp(g + [-0.15, 0.25, 0.03], 0.0, 1.5),
        wp(g + [-0.15, 0.25, 0.0], 0.0, 0.3),
        wp(g + [-0.15, 0.25, 0.0], 0.08, 0.3),
    ]
    sim = RopeSimulator(scene)
    r = sim.rollout(sim.initial_state(), plan, NO_SHOTS)
    assert r.ok, r.failure
    return sim.rope_points(r.final_state, "rope")


def test_the_holder_of_a_rope_holds_it_whatever_it_is_called_and_by_its_weight():
    """The same shape_rope-like scene with its 2 kg holder called "clamp" (fixed, as perception marks it),
    "grey_block" or "weight" gives bit-identical rollouts, in which the end under it stays within 1 mm while the
    free end is dragged 30 cm; a 5 g holder of the same shape lets the end out (it moves over 1 cm)."""
    finals = {
        name: _drag_free_end(_shape_rope_like(name, fixed))
        for name, fixed in (("clamp", True), ("grey_block", False), ("weight", False))
    }
    np.testing.assert_array_equal(finals["grey_block"], finals["clamp"])
    np.testing.assert_array_equal(finals["weight"], finals["clamp"])
    start = _shape_rope_like("clamp", True).deformables[0].points
    assert np.linalg.norm(finals["clamp"][0] - start[0]) < 0.001
    assert np.linalg.norm(finals["clamp"][-1] - start[-1]) > 0.2  # the free end did go
    light = _drag_free_end(_shape_rope_like("weight", False, holder_kg=0.005))
    assert np.linalg.norm(light[0] - start[0]) > 0.01
