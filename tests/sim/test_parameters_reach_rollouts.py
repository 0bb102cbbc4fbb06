"""Every physical parameter a scene stores (the VLM's Q2 for rigid objects, Q4/Q5 for deformables) changes what
its simulator predicts: for each, two values in a small scene where it matters give rollouts that differ."""

from __future__ import annotations

import math

import numpy as np
import pytest

from simpact.actions import Descend, Grasp, Lift, action_to_waypoints
from simpact.core import geometry as geo
from simpact.core.scene import (
    DOWNWARD_QUAT_WXYZ,
    DeformableObject,
    GripperSpec,
    Material,
    RigidObject,
    SceneSpec,
)
from simpact.core.types import Pose, Waypoint
from simpact.sim.mujoco import MujocoSimulator, RigidSimConfig
from simpact.sim.protocol import RecordOptions
from simpact.sim.rope import RopeSimulator

from .test_rope_friction import AWAY, u_points

G = 9.81
NO_SHOTS = RecordOptions(screenshots=False)


def _hold(g: GripperSpec, seconds: float) -> list[Waypoint]:
    return [Waypoint(pose=g.start, gripper_width_m=g.start_width_m, duration_s=seconds)]


# --- rigid objects (Q2: mass, friction, centre of mass) in MuJoCo ------------------------------------------------
def _lift_height_m(mass_kg: float) -> float:
    """Final height of a 4 x 4 x 6 cm box after pads (mu 0.8, 20 N each, so 32 N of friction) grasp it and lift it
    10 cm."""
    box = RigidObject(
        name="box",
        shape="box",
        size_m=(0.04, 0.04, 0.06),
        pose=Pose(position=(0.5, 0, 0.03)),
        mass_kg=mass_kg,
        friction=0.8,
    )
    grip = GripperSpec(
        start=Pose(position=(0.5, 0, 0.15), quat_wxyz=DOWNWARD_QUAT_WXYZ), finger_friction=0.8, max_grip_force_n=20.0
    )
    sim = MujocoSimulator(SceneSpec(objects=(box,), gripper=grip))
    wps = action_to_waypoints([Descend(delta_z=0.11), Grasp(width=0.0), Lift(delta_z=0.1)], grip.start, 0.1)
    r = sim.rollout(sim.initial_state(), wps, NO_SHOTS)
    assert r.ok, r.failure
    return float(r.final.objects["box"].position_m[2])


def test_a_rigid_objects_mass_decides_whether_the_grasp_can_lift_it():
    """A 0.5 kg box (4.9 N) is lifted by 32 N of pad friction, a 5 kg one (49 N) stays on the table."""
    assert _lift_height_m(0.5) > 0.1
    assert _lift_height_m(5.0) < 0.04


def test_a_rigid_objects_friction_sets_how_far_it_slides():
    """The same push of 1 m/s slides a box of mu 0.2 three times as far as one of mu 0.6 (v^2 / (2 mu g))."""

    def slide(mu):
        box = RigidObject(name="box", shape="box", size_m=(0.05,) * 3, pose=Pose(position=(0.2, 0, 0.025)), friction=mu)
        scene = SceneSpec(objects=(box,), gripper=AWAY)
        sim = MujocoSimulator(scene, RigidSimConfig(initial_settle_s=0.05, settle_s=0.0))
        sim.set_state(sim.initial_state())
        sim.data.qvel[sim.index.object_qvel["box"]] = 1.0
        r = sim.rollout(sim.get_state(), _hold(AWAY, 1.0), NO_SHOTS)
        return float(r.final.objects["box"].position_m[0] - 0.2)

    np.testing.assert_allclose(slide(0.2) / slide(0.6), 3.0, rtol=0.1)


def test_a_rigid_objects_centre_of_mass_decides_whether_it_stands():
    """A 4 x 4 x 20 cm post stands with its centre of mass in the middle and falls over (tilt > 45 deg) with it
    3 cm to the side, beyond its 2 cm half-width."""

    def tilt_deg(com):
        post = RigidObject(
            name="post",
            shape="box",
            size_m=(0.04, 0.04, 0.2),
            pose=Pose(position=(0.5, 0, 0.1)),
            mass_kg=0.3,
            com_offset_m=com,
        )
        scene = SceneSpec(objects=(post,), gripper=AWAY)
        sim = MujocoSimulator(scene, RigidSimConfig(initial_settle_s=0.0))
        r = sim.rollout(sim.initial_state(), _hold(AWAY, 1.5), NO_SHOTS)
        return math.degrees(geo.tilt_angle(r.final.objects["post"].quat_wxyz))

    assert tilt_deg((0.0, 0.0, 0.0)) < 1.0
    assert tilt_deg((0.03, 0.0, 0.0)) > 45.0


# --- the rope (Q4: Young's modulus, Poisson's ratio, density; the material's friction and damping) ---------------
def _u_after_s(mu: float = 0.8, seconds: float = 1.0, total_mass_kg: float | None = None, **mat) -> np.ndarray:
    """The centreline (N, 3) of a rope released in a U (see test_rope_friction.u_points), ``seconds`` later."""
    X = u_points()
    m = Material(model="rope", **{"youngs_modulus_pa": 1e6, "density_kg_m3": 1100.0, "friction": mu, **mat})
    rope = DeformableObject(
        name="rope",
        solver="pd",
        particles_m=tuple(map(tuple, X)),
        radius_m=0.0045,
        material=m,
        total_mass_kg=total_mass_kg,
    )
    sim = RopeSimulator(SceneSpec(deformables=(rope,), gripper=AWAY))
    r = sim.rollout(sim.initial_state(), _hold(AWAY, seconds), NO_SHOTS)
    assert r.ok, r.failure
    return sim.rope_points(r.final_state, "rope")


@pytest.mark.parametrize(
    ("field", "a", "b", "mu"),
    [
        ("youngs_modulus_pa", 1e6, 2e5, 0.8),  # a stiffer rope pushes harder against the table's friction
        ("density_kg_m3", 1100.0, 400.0, 0.8),  # a lighter rope has less friction to hold its bend
        ("friction", 0.8, 0.1, None),
        ("damping", 0.0, 30.0, 0.05),  # the U straightening on a slippery table, damped or not
    ],
)
def test_each_rope_material_parameter_changes_how_a_released_u_relaxes(field, a, b, mu):
    """Two values of one material parameter give centrelines 1 s after release that differ by more than 1 mm."""
    kw = {} if mu is None else {"mu": mu}
    xa, xb = _u_after_s(**kw, **{field: a}), _u_after_s(**kw, **{field: b})
    assert np.abs(xa - xb).max() > 0.001, f"{field}: {np.abs(xa - xb).max() * 1e3:.3f} mm"


def test_the_ropes_total_mass_overrides_its_density():
    """total_mass_kg (the scene's measured mass) replaces density * volume: a 10 g U relaxes unlike the 35 g one
    its density gives; Poisson's ratio does not enter a rod without twist (docs/rope.md), so it changes nothing."""
    base = _u_after_s()
    assert np.abs(_u_after_s(total_mass_kg=0.01) - base).max() > 0.001
    np.testing.assert_array_equal(_u_after_s(poisson_ratio=0.45), base)


# --- MPM bodies (Q5: material, E, Poisson's ratio, density, friction angle, yield stress; friction, damping) ------
@pytest.fixture(scope="module")
def warp():
    return pytest.importorskip("warp", reason="the Warp MPM solver needs the simpact[mpm] extra (warp-lang)")


def _mpm_final(
    material: Material, *, size=(0.04, 0.04, 0.04), z0=0.02, seconds=0.3, tilt_deg=0.0, total_mass_kg=None
) -> np.ndarray:
    """Particles (N, 3) of a block dropped from ``z0`` onto a table tilted by ``tilt_deg``, ``seconds`` later."""
    from simpact.sim.mpm import MPMConfig, MPMSimulator, block_particles

    P = block_particles((0.5, 0.0), size, 0.006, z0_m=z0, jitter=0.1, seed=0)
    body = DeformableObject(
        name="body",
        solver="mpm",
        particles_m=tuple(map(tuple, P)),
        radius_m=0.003,
        material=material,
        total_mass_kg=total_mass_kg,
    )
    th = math.radians(tilt_deg)
    scene = SceneSpec(deformables=(body,), gripper=AWAY, gravity_m_s2=(G * math.sin(th), 0.0, -G * math.cos(th)))
    sim = MPMSimulator(scene, MPMConfig(time_scaling="real_time", settle_s=0.0))
    r = sim.rollout(sim.initial_state(), _hold(AWAY, seconds), NO_SHOTS)
    assert r.ok, r.failure
    return r.final_state.x_m


JELLY = Material(model="jelly", youngs_modulus_pa=1.0e4, poisson_ratio=0.3, density_kg_m3=1000.0, friction=0.6)


@pytest.mark.parametrize(
    ("field", "value", "kw"),
    [
        ("youngs_modulus_pa", 2.0e3, {"z0": 0.04}),  # below the simulation stiffness cap (MPMConfig.max_sim_youngs_pa)
        ("poisson_ratio", 0.45, {}),
        ("density_kg_m3", 3000.0, {}),
        ("damping", 100.0, {"z0": 0.04}),
        ("friction", 0.05, {"tilt_deg": 20.0}),  # on a 20 deg slope: mu 0.6 holds the block, 0.05 does not
    ],
)
def test_each_mpm_material_parameter_changes_a_dropped_jellys_rollout(warp, field, value, kw):
    """A 4 cm jelly cube dropped 2 or 4 cm: changing one parameter moves some particle by more than 1 mm after 0.3 s."""
    xa = _mpm_final(JELLY, **kw)
    xb = _mpm_final(JELLY.model_copy(update={field: value}), **kw)
    assert np.abs(xa - xb).max() > 0.001, f"{field}: {np.abs(xa - xb).max() * 1e3:.3f} mm"


def test_an_mpm_bodys_total_mass_overrides_its_density(warp):
    """A 4 cm jelly cube of total_mass_kg 0.2 (density 3125) lands unlike the 64 g its density gives."""
    assert np.abs(_mpm_final(JELLY, total_mass_kg=0.2) - _mpm_final(JELLY)).max() > 0.001


def test_the_yield_stress_decides_how_much_a_dropped_plasticine_block_flattens(warp):
    """Dropped 5 cm, a plasticine cube of yield stress 3 kPa flattens more than one of 30 kPa (its top ends lower)."""
    mat = Material(
        model="plasticine",
        youngs_modulus_pa=2.0e4,
        poisson_ratio=0.3,
        density_kg_m3=1400.0,
        yield_stress_pa=3.0e3,
        friction=0.6,
    )
    soft = _mpm_final(mat, z0=0.05, seconds=0.4)
    hard = _mpm_final(mat.model_copy(update={"yield_stress_pa": 3.0e4}), z0=0.05, seconds=0.4)
    assert np.percentile(soft[:, 2], 95) < np.percentile(hard[:, 2], 95) - 0.001


def test_the_friction_angle_decides_how_far_a_sand_column_spreads(warp):
    """A 4 cm sand column spreads wider with a friction angle of 15 deg than with 45 deg."""
    sand = Material(
        model="sand",
        youngs_modulus_pa=2.0e4,
        poisson_ratio=0.3,
        density_kg_m3=1500.0,
        friction_angle_deg=45.0,
        friction=1.0,
    )

    def spread(x):
        return float(np.percentile(np.linalg.norm(x[:, :2] - x[:, :2].mean(axis=0), axis=1), 95))

    steep = _mpm_final(sand, size=(0.04, 0.04, 0.04), z0=0.0, seconds=0.4)
    flat = _mpm_final(
        sand.model_copy(update={"friction_angle_deg": 15.0}), size=(0.04, 0.04, 0.04), z0=0.0, seconds=0.4
    )
    assert spread(flat) > spread(steep) + 0.002
