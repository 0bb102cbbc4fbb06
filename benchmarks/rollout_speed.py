"""Rigid rollout speed: simpact's MuJoCo rollout versus a bare mj_step loop over the same compiled model.

Both step the same model for the same simulated time with the same gripper commands (the bare loop replays
the commanded mocap pose and finger targets that simpact computes, so both simulate the same contacts);
simpact additionally interpolates the waypoints, checks for divergence and takes snapshots (and, in the
last row, screenshots).

    python benchmarks/rollout_speed.py [--repeat 7]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from simpact.actions.plan_file import load_plan, plan_waypoints
from simpact.bench import print_figures, print_table, timeit
from simpact.core.scene import SceneSpec
from simpact.core.types import GripperState
from simpact.sim.mujoco import MujocoSimulator
from simpact.sim.mujoco.gl import mujoco
from simpact.sim.protocol import RecordOptions

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args()

    scene = SceneSpec.load(ROOT / "examples/scenes/carton.json")
    start = GripperState(pose=scene.gripper.start, width_m=scene.gripper.start_width_m)
    actions = load_plan(ROOT / "examples/plans/push_low.json")
    from simpact.actions import Push

    actions = (*actions, Push(delta_x=-0.05))  # five actions
    waypoints = plan_waypoints(actions, start, scene.workspace)
    sim = MujocoSimulator(scene)
    s0 = sim.initial_state()
    no_shots, shots = RecordOptions(screenshots=False), RecordOptions(screenshots=True)
    probe = sim.rollout(s0, waypoints, no_shots)
    n_steps = int(round(probe.sim_time_s / sim.model.opt.timestep))

    # The same commands simpact sends, precomputed, replayed by the leanest possible loop.
    from simpact.core.types import Pose
    from simpact.sim.trajectory import GripperTrajectory, sample_many

    ce = sim.config.control_every
    dt = sim.model.opt.timestep
    traj = GripperTrajectory(
        Pose(position=start.pose.position, quat_wxyz=start.pose.quat_wxyz), start.width_m, waypoints
    )
    P, Q, W = sample_many(traj, (np.arange(n_steps // ce) + 1) * dt * ce)
    ix = sim.index

    def bare():
        sim.set_state(s0)
        m, d = sim.model, sim.data
        for k in range(len(P)):
            d.mocap_pos[0] = P[k]
            d.mocap_quat[0] = Q[k]
            d.ctrl[ix.finger_act[0]] = d.ctrl[ix.finger_act[1]] = W[k] / 2
            mujoco.mj_step(m, d, ce)

    t_bare, _ = timeit(bare, args.repeat)
    t_plain, _ = timeit(lambda: sim.rollout(s0, waypoints, no_shots), args.repeat)
    t_shots, _ = timeit(lambda: sim.rollout(s0, waypoints, shots), args.repeat)
    sim.close()
    ratio = t_plain / t_bare
    print_table(
        ["run", "seconds", "rollouts/s", "steps/s", "vs bare MuJoCo"],
        [
            ["bare mj_step loop", t_bare, 1 / t_bare, n_steps / t_bare, 1.0],
            ["simpact rollout, no screenshots", t_plain, 1 / t_plain, n_steps / t_plain, ratio],
            [
                f"simpact rollout, {len(waypoints)} screenshots 640x480",
                t_shots,
                1 / t_shots,
                n_steps / t_shots,
                t_shots / t_bare,
            ],
        ],
        title=f"carton push, {len(waypoints)} actions, {probe.sim_time_s:.2f} s simulated ({n_steps} steps of "
        f"{sim.model.opt.timestep * 1e3:.0f} ms), median of {args.repeat}",
    )
    print_figures(
        {
            "ratio_vs_bare_mujoco": round(ratio, 3),
            "rollout_seconds_no_screenshots": round(t_plain, 4),
            "rollout_seconds_with_screenshots": round(t_shots, 4),
            "bare_mujoco_seconds": round(t_bare, 4),
            "rollouts_per_s_no_screenshots": round(1 / t_plain, 2),
            "rollouts_per_s_with_screenshots": round(1 / t_shots, 2),
            "actions": len(waypoints),
            "simulated_seconds": round(probe.sim_time_s, 3),
        }
    )


if __name__ == "__main__":
    main()
