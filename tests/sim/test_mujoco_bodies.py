"""``read_bodies``: the poses, speeds and contacts a rigid check reads, on tiny scenes built inline."""

from __future__ import annotations

import numpy as np
import pytest

from simpact.core.scene import DOWNWARD_QUAT_WXYZ, GripperSpec, RigidObject, SceneSpec
from simpact.core.types import Pose, Waypoint
from simpact.sim.mujoco import MujocoSimulator, RigidSimConfig
from simpact.sim.mujoco.bodies import GRIPPER, read_bodies
from simpact.sim.protocol import RecordOptions

G = 9.81
AWAY = GripperSpec(start=Pose(position=(0.3, 0.3, 0.3), quat_wxyz=DOWNWARD_QUAT_WXYZ))


def _box(name: str, xyz, size=(0.05, 0.05, 0.05), **kw) -> RigidObject:
    return RigidObject(name=name, shape="box", size_m=size, pose=Pose(position=xyz), **kw)


def test_a_falling_box_moves_at_g_t_and_its_pose_is_the_body_origin():
    """After t of free fall the linear speed is g t (within the integrator's g dt per step) and nothing turns."""
    scene = SceneSpec(objects=(_box("box", (0.5, 0.0, 0.8)),), gripper=AWAY)
    sim = MujocoSimulator(scene, RigidSimConfig(initial_settle_s=0.0, settle_s=0.0))
    wps = [Waypoint(pose=AWAY.start, gripper_width_m=0.1, duration_s=0.2)]
    r = sim.rollout(sim.initial_state(), wps, RecordOptions(screenshots=False))
    sim.set_state(r.final_state)
    bodies = read_bodies(sim.model, sim.data, sim.index)
    lin, ang = bodies.speeds["box"]
    assert lin == pytest.approx(G * r.sim_time_s, abs=2 * G * scene.timestep_s)
    assert ang == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(bodies.pose("box").position, sim.data.xpos[sim.index.object_body["box"]], atol=0)
    assert bodies.touching == frozenset() and not bodies.held("box")


def test_a_box_on_another_touches_it_and_a_fixed_object_has_zero_speeds():
    """Stacked boxes are in contact with each other, not with the gripper; a fixed object reads (0, 0)."""
    scene = SceneSpec(
        objects=(
            _box("lower", (0.5, 0.0, 0.025)),
            _box("upper", (0.5, 0.0, 0.075)),
            _box("post", (0.4, 0.2, 0.025), fixed=True),
        ),
        gripper=AWAY,
    )
    sim = MujocoSimulator(scene)
    sim.set_state(sim.initial_state())
    bodies = read_bodies(sim.model, sim.data, sim.index, touched={"lower|upper": True})
    assert bodies.in_contact("lower", "upper") and bodies.in_contact("upper", "lower")
    assert not bodies.in_contact("upper", "post") and not bodies.held("upper")
    assert not bodies.in_contact("upper", "no_such_object")
    assert bodies.speeds["post"] == (0.0, 0.0)
    assert bodies.touched_during("lower", "upper") and not bodies.touched_during("upper", "lower")
    with pytest.raises(KeyError):
        bodies.pose("no_such_object")


def test_jaws_resting_on_a_box_hold_it():
    """Fingertips pressed into a wide slab's top count as the gripper touching it."""
    start = Pose(position=(0.5, 0.0, 0.045), quat_wxyz=DOWNWARD_QUAT_WXYZ)
    scene = SceneSpec(
        objects=(_box("slab", (0.5, 0.0, 0.02), size=(0.25, 0.25, 0.04), fixed=True),),
        gripper=GripperSpec(start=start, start_width_m=0.08),
    )
    sim = MujocoSimulator(scene)
    sim.set_state(sim.initial_state())
    bodies = read_bodies(sim.model, sim.data, sim.index)
    assert bodies.held("slab") and bodies.in_contact(GRIPPER, "slab")
