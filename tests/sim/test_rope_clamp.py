"""The rope simulator holds particles that a rigid object rests on (a heavy block clamps a rope by friction)."""

from __future__ import annotations

import numpy as np

from simpact.core.scene import DOWNWARD_QUAT_WXYZ, DeformableObject, Material, RigidObject, SceneSpec
from simpact.core.types import Pose, Waypoint
from simpact.sim.protocol import RecordOptions
from simpact.sim.rope import RopeSimulator
from simpact.sim.rope.contact import clamped_particles

R = 0.005
N = 30
X0 = np.stack([np.linspace(0.3, 0.6, N), np.zeros(N), np.full(N, R)], axis=1)  # 1 cm spacing along x


def _rope() -> DeformableObject:
    mat = Material(model="rope", youngs_modulus_pa=1e6, density_kg_m3=1100.0, friction=0.6)
    return DeformableObject(name="rope", solver="pd", particles_m=tuple(map(tuple, X0)), radius_m=R, material=mat)


def _block(x_c: float) -> RigidObject:
    # 5.5 cm long over the rope's start, resting on the table (bottom z = 0): covers x in [x_c +- 0.0275].
    return RigidObject(
        name="clamp",
        shape="box",
        size_m=(0.055, 0.08, 0.045),
        pose=Pose(position=(x_c, 0.0, 0.0225), quat_wxyz=(1.0, 0.0, 0.0, 0.0)),
        mass_kg=2.0,
    )


def test_particles_under_a_resting_block_are_selected_and_no_others():
    """Exactly the particles whose centre lies inside the block's footprint (x within 0.3 +- 0.0275) are clamped;
    a block beside the rope (footprint clear of it) clamps none."""
    got = clamped_particles(X0, np.full(N, R), [_block(0.3)])
    expect = np.abs(X0[:, 0] - 0.3) <= 0.0275
    np.testing.assert_array_equal(got, expect)
    assert expect.sum() == 3
    beside = _block(0.3).model_copy(update={"pose": Pose(position=(0.3, 0.06, 0.0225), quat_wxyz=(1.0, 0.0, 0.0, 0.0))})
    assert not clamped_particles(X0, np.full(N, R), [beside]).any()


def test_a_block_resting_on_the_rope_end_holds_it_while_the_free_end_is_dragged():
    """Dragging the free end 15 cm moves the unclamped rope's first particle by centimetres; with a block resting
    on the first particles they stay exactly where they started (atol 1e-9 m) and the rope stays near its length."""
    sim_free = RopeSimulator(SceneSpec(deformables=(_rope(),)))
    sim_clamp = RopeSimulator(SceneSpec(deformables=(_rope(),), objects=(_block(0.3),)))
    out = {}
    for key, sim in (("free", sim_free), ("clamp", sim_clamp)):
        end = X0[-1]

        def wp(p, w, d):
            return Waypoint(
                pose=Pose(position=tuple(float(v) for v in p), quat_wxyz=DOWNWARD_QUAT_WXYZ),
                gripper_width_m=w,
                duration_s=d,
            )

        plan = [
            wp(end + [0, 0, 0.06], 0.1, 0.4),
            wp(end + [0, 0, 0.01], 0.1, 0.4),
            wp(end + [0, 0, 0.01], 0.0, 0.3),
            wp(end + [-0.25, 0.2, 0.03], 0.0, 1.5),
        ]
        r = sim.rollout(sim.initial_state(), plan, RecordOptions(screenshots=False))
        assert r.ok, r.failure
        out[key] = sim.rope_points(r.final_state, "rope")
    held = clamped_particles(X0, np.full(N, R), [_block(0.3)])
    np.testing.assert_allclose(out["clamp"][held], X0[held], atol=1e-9)
    assert np.linalg.norm(out["free"][0] - X0[0]) > 0.02
    length = float(np.sum(np.linalg.norm(np.diff(out["clamp"], axis=0), axis=1)))
    np.testing.assert_allclose(length, 0.29, rtol=0.05)
