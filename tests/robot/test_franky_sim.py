"""The Franka world against the real protocol: franky (the real client) drives franky-sim's simulated FR3 over
loopback through simpact's safety layer. Slow: the server runs the arm in real time."""

from __future__ import annotations

import numpy as np
import pytest

from simpact.core.types import WorkspaceLimits
from simpact.robot import frankysim
from simpact.robot.safety import SafetyLimits
from tests.robot.test_safety import wp

pytestmark = pytest.mark.slow
pytest.importorskip("franky", reason="needs franky: pip install 'simpact[franka]'")
if not frankysim.installed():
    pytest.skip(f"franky-sim is not installed; install it with: {frankysim.INSTALL_HINT}", allow_module_level=True)

# A 6 cm, 300 g box on franky-sim's floor (z = 0) in front of the FR3.
BOX = "box,0.55,0.0,0.03,0.06,0.06,0.06,0.3"
LIMITS = SafetyLimits(
    workspace=WorkspaceLimits(x=(0.3, 0.75), y=(-0.3, 0.3), z=(0.0, 0.6)),
    table_z_m=0.0,
    table_margin_m=0.01,
    max_speed_m_s=0.25,
    max_accel_m_s2=1.0,
    max_step_m=0.25,
)
PUSH = [
    wp(0.48, 0.0, 0.33, width=0.08, duration=2.5),  # from the start pose (0.554, 0, 0.521)
    wp(0.42, 0.0, 0.15, width=0.0, duration=2.5),  # close the hand on the way down
    wp(0.42, 0.0, 0.03, width=0.0, duration=2.0),  # behind the box, 3 cm above the floor
    wp(0.62, 0.0, 0.03, width=0.0, duration=4.0),  # push 20 cm forward
    wp(0.62, 0.0, 0.15, width=0.08, duration=2.0),
]  # lift and open


def test_a_planned_push_through_franky_reaches_every_waypoint_and_moves_the_box(tmp_path):
    """Each waypoint's TCP within 5 mm, the hand's width within 5 mm of the command (0.1 caps at 8 cm), and the
    box pushed forward by the fingers (7-13 cm: the TCP travels 20 cm, contact starts after about 9)."""
    from simpact.robot.franka import make_franka

    with frankysim.FrankySim(boxes=(BOX,)) as sim:
        start = sim.bodies()["box"]["position"]
        world = make_franka(
            "push the red box forward",
            host=sim.host,
            realtime="ignore",
            dry_run=False,
            camera="none",
            safety=LIMITS.model_dump(),
            state_dir=str(tmp_path),
        )
        try:
            ex = world.execute(PUSH)
            end = sim.bodies()["box"]["position"]
        finally:
            world.close()
    rec = world.history[-1]
    print(
        "tracking_mm",
        np.round(np.array(rec["tracking_m"]) * 1000, 2).tolist(),
        "widths_mm",
        np.round(np.array(rec["widths_m"]) * 1000, 1).tolist(),
        "box_dx_mm",
        round((end[0] - start[0]) * 1000, 1),
        "seconds",
        round(ex.seconds, 1),
    )
    assert ex.ok, ex.failure
    assert max(rec["tracking_m"]) < 0.005
    np.testing.assert_allclose(rec["widths_m"], [min(w.gripper_width_m, 0.08) for w in PUSH], atol=0.005)
    assert 0.07 < end[0] - start[0] < 0.13 and abs(end[1] - start[1]) < 0.02


def test_a_waypoint_under_the_floor_never_reaches_the_simulated_arm(tmp_path):
    """The safety layer refuses the plan before franky sends anything: the arm has not moved at all."""
    from simpact.robot.franka import make_franka

    with frankysim.FrankySim() as sim:
        world = make_franka(
            "push",
            host=sim.host,
            realtime="ignore",
            dry_run=False,
            camera="none",
            safety=LIMITS.model_dump(),
            state_dir=str(tmp_path),
        )
        try:
            before = world.arm.tcp_pose().p
            ex = world.execute([wp(0.5, 0.0, 0.3), wp(0.5, 0.0, 0.005)])
            after = world.arm.tcp_pose().p
        finally:
            world.close()
    assert "below the floor" in ex.failure
    np.testing.assert_allclose(after, before, atol=1e-4)


@pytest.mark.parametrize("plan, success", [("reference_solution", True), ("naive_plan", False)])
def test_a_lab_task_run_by_the_simulated_fr3_through_franky_gets_the_labs_verdict(plan, success, tmp_path):
    """non_toppling_push (seed 0) rebuilt on franky-sim's floor (the lab's objects, poses, masses and frictions,
    the lab's priority rule), the lab's own plan sent through franky, the final poses judged by the lab's own
    verdict: the low push keeps the carton upright and aligned with the row, the high push topples it, as in the
    lab. Limits for the lab's plan: 0.5 m/s, 2 m/s^2, 30 cm steps (its descent is 27 cm in 1 s)."""
    from simpact.core.types import Pose, Waypoint
    from simpact.lab import registry as lab
    from simpact.robot.franka import make_franka
    from simpact.sim.mujoco.builder import contact_priority
    from simpact.sim.mujoco.gl import mujoco

    task = lab.make("non_toppling_push", seed=0)
    bodies = []
    for o in task.scene.objects:
        p = task.object_pose(o.name)
        bodies.append(
            {
                "name": o.name,
                "shape": o.shape,
                "size_m": list(o.size_m),
                "position": list(p.position),
                "quat_wxyz": list(p.quat_wxyz),
                "mass_kg": o.mass_kg,
                "friction": o.friction,
                "priority": contact_priority(o.friction),
            }
        )
    g = task.scene.gripper.start
    to_start = [
        Waypoint(
            pose=Pose(position=(0.45, g.position[1], 0.42), quat_wxyz=g.quat_wxyz), gripper_width_m=0.0, duration_s=2.0
        ),
        Waypoint(pose=g, gripper_width_m=0.0, duration_s=2.0),
    ]
    limits = LIMITS.model_copy(
        update={
            "workspace": WorkspaceLimits(x=(0.2, 0.8), y=(-0.4, 0.4), z=(0.0, 0.6)),
            "max_speed_m_s": 0.5,
            "max_accel_m_s2": 2.0,
            "max_step_m": 0.3,
        }
    )
    with frankysim.FrankySim(bodies=bodies, floor_friction=task.scene.table.friction) as sim:
        world = make_franka(
            "push",
            host=sim.host,
            realtime="ignore",
            dry_run=False,
            camera="none",
            safety=limits.model_dump(),
            state_dir=str(tmp_path),
        )
        try:
            ex = world.execute(to_start + getattr(task, plan)())
            end = sim.bodies()
        finally:
            world.close()
    assert ex.ok, ex.failure
    for name, b in end.items():
        a = task.index.object_qpos[name]
        task.data.qpos[a : a + 3], task.data.qpos[a + 3 : a + 7] = b["position"], b["quat_wxyz"]
    task.data.qvel[:] = 0.0
    mujoco.mj_forward(task.model, task.data)
    verdict = task.verdict()
    print(plan, verdict, "tracking_mm", np.round(np.array(world.history[-1]["tracking_m"]) * 1000, 2).tolist())
    assert verdict.success is success, verdict.reason
    assert max(world.history[-1]["tracking_m"]) < 0.005
