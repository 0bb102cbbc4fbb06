"""Each MuJoCo contact takes the friction the scene specifies (docs/contacts.md): object-table from the object,
object-object the lower of the two, gripper-anything from the pads. Checked against Coulomb's closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from simpact.core.scene import DOWNWARD_QUAT_WXYZ, GripperSpec, RigidObject, SceneSpec
from simpact.core.types import Pose, Waypoint
from simpact.sim.mujoco import MujocoSimulator, RigidSimConfig
from simpact.sim.protocol import RecordOptions

G = 9.81
NO_SHOTS = RecordOptions(screenshots=False)
AWAY = GripperSpec(start=Pose(position=(0.1, 0.45, 0.4), quat_wxyz=DOWNWARD_QUAT_WXYZ))  # far from every object
CUBE = (0.05, 0.05, 0.05)


def _cube(name: str, mu: float, x: float = 0.2, z: float = 0.025, **kw) -> RigidObject:
    return RigidObject(name=name, shape="box", size_m=CUBE, pose=Pose(position=(x, 0.0, z)), friction=mu, **kw)


def _slide_m(scene: SceneSpec, name: str, v0_m_s: float = 1.0, seconds: float = 1.4) -> float:
    """Distance ``name`` slides along +x after being given ``v0_m_s``, held gripper far away."""
    sim = MujocoSimulator(scene, RigidSimConfig(initial_settle_s=0.05, settle_s=0.0))
    s0 = sim.initial_state()
    sim.set_state(s0)
    sim.data.qvel[sim.index.object_qvel[name]] = v0_m_s
    hold = [Waypoint(pose=scene.gripper.start, gripper_width_m=scene.gripper.start_width_m, duration_s=seconds)]
    r = sim.rollout(sim.get_state(), hold, NO_SHOTS)
    assert r.ok, r.failure
    return float(r.final.objects[name].position_m[0] - r.initial.objects[name].position_m[0])


@pytest.mark.parametrize("mu", [0.1, 0.3, 0.6])
def test_a_box_slides_the_coulomb_distance_of_its_own_friction_on_the_table(mu):
    """A 5 cm box given 1 m/s on a mu 0.6 table stops after v^2 / (2 mu g) of its own mu (rtol 10 %)."""
    scene = SceneSpec(objects=(_cube("box", mu),), gripper=AWAY)
    assert scene.table.friction == 0.6
    np.testing.assert_allclose(_slide_m(scene, "box"), 1.0 / (2 * mu * G), rtol=0.10)


@pytest.mark.parametrize(("top", "bottom"), [(0.2, 0.9), (0.9, 0.2)])
def test_a_box_sliding_on_another_takes_the_lower_of_the_two_frictions(top, bottom):
    """A cube given 1 m/s on a fixed slab slides v^2 / (2 min(mu_a, mu_b) g) whichever of the two is slipperier."""
    slab = RigidObject(
        name="slab",
        shape="box",
        size_m=(0.8, 0.3, 0.02),
        pose=Pose(position=(0.5, 0.0, 0.01)),
        friction=bottom,
        fixed=True,
    )
    scene = SceneSpec(objects=(slab, _cube("box", top, x=0.25, z=0.02 + 0.025)), gripper=AWAY)
    np.testing.assert_allclose(_slide_m(scene, "box"), 1.0 / (2 * min(top, bottom) * G), rtol=0.10)


def _creep_m(mu: float, tilt_deg: float, seconds: float = 0.8) -> float:
    """How far a resting cube moves downhill in ``seconds`` on the table tilted by ``tilt_deg`` (gravity tilted)."""
    th = math.radians(tilt_deg)
    scene = SceneSpec(
        objects=(_cube("box", mu, x=0.5),), gripper=AWAY, gravity_m_s2=(G * math.sin(th), 0.0, -G * math.cos(th))
    )
    sim = MujocoSimulator(scene, RigidSimConfig(initial_settle_s=0.0, settle_s=0.0))
    hold = [Waypoint(pose=AWAY.start, gripper_width_m=AWAY.start_width_m, duration_s=seconds)]
    r = sim.rollout(sim.initial_state(), hold, NO_SHOTS)
    return float(r.final.objects["box"].position_m[0] - 0.5)


@pytest.mark.parametrize("mu", [0.1, 0.3, 0.6])
def test_a_box_on_a_slope_starts_sliding_at_the_arctangent_of_its_friction(mu):
    """The tilt at which a resting cube first slides 5 mm in 0.8 s (bisection to 0.1 deg) is atan(mu) within 1 deg;
    3 deg below it the cube creeps under 0.5 mm."""
    lo, hi = 0.0, 40.0
    while hi - lo > 0.1:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if _creep_m(mu, mid) > 0.005 else (mid, hi)
    critical = math.degrees(math.atan(mu))
    assert abs(hi - critical) < 1.0, f"slides from {hi:.2f} deg, atan(mu) = {critical:.2f} deg"
    assert abs(_creep_m(mu, critical - 3.0)) < 5e-4


@pytest.mark.parametrize(("pad_mu", "held"), [(0.8, True), (0.3, False)])
def test_a_grasped_box_slips_exactly_when_the_pads_friction_cannot_carry_its_weight(pad_mu, held):
    """Pads squeezing a 2 kg box with 20 N each hold it if 2 mu_pad 20 N > m g (mu_pad 0.8: 32 N > 19.6 N) and
    drop it otherwise (0.3: 12 N); the box's own friction (2.0) plays no part."""
    box = RigidObject(
        name="box",
        shape="box",
        size_m=(0.04, 0.04, 0.06),
        pose=Pose(position=(0.5, 0, 0.03)),
        mass_kg=2.0,
        friction=2.0,
    )
    grip = GripperSpec(
        start=Pose(position=(0.5, 0, 0.15), quat_wxyz=DOWNWARD_QUAT_WXYZ), finger_friction=pad_mu, max_grip_force_n=20.0
    )
    scene = SceneSpec(objects=(box,), gripper=grip)
    from simpact.actions import Descend, Grasp, Lift, action_to_waypoints

    sim = MujocoSimulator(scene)
    wps = action_to_waypoints([Descend(delta_z=0.11), Grasp(width=0.0), Lift(delta_z=0.1)], grip.start, 0.1)
    r = sim.rollout(sim.initial_state(), wps, NO_SHOTS)
    assert r.ok, r.failure
    lifted = r.final.objects["box"].position_m[2] > 0.03 + 0.07
    assert lifted == held
