"""Rope benchmarks: planner rope speed, a full shape_rope rollout, and planner rope vs MuJoCo flex rope.

Run: ``PYTHONPATH=src python benchmarks/deformables_rope.py``. Prints a table, then one JSON line with
``rope_steps_per_s``, ``rope_rollout_seconds`` and ``rope_vs_flex_centerline_mean_m`` (and more).

Two comparisons. (1) A synthetic one: both ropes driven by the same ``GripperTrajectory`` from the same
straight centreline (in MuJoCo a mocap body follows the commanded TCP and, while the jaws are closed, connect
equalities tie it to the vertices between the jaws at closing, the planner rope's ``grasp_region`` rule),
against the inelastic and the elastic flex rope. (2) The acceptance figure, ``rope_vs_flex_centerline_mean_m``:
the lab's own shape_rope worlds (elastic flex rope, clamped, randomized; evaluation seeds 100-104), a
grasp-and-pull of the perceived free end executed in the lab and simulated on the planner rope with the lab
rope's material; the offline U plan is reported beside it. Distances: mean over arc-length-matched points after
the release.
"""

from __future__ import annotations

import json
import time

import numpy as np

from simpact.core import geometry as geo
from simpact.core.scene import DOWNWARD_QUAT_WXYZ, DeformableObject, Material, SceneSpec
from simpact.core.types import Pose, Waypoint
from simpact.sim.measures.distances import centerline_distance_m
from simpact.sim.measures.rope import rope_metrics
from simpact.sim.protocol import RecordOptions
from simpact.sim.rope import RopeConfig, RopeSimulator, grasp_region
from simpact.sim.trajectory import GripperTrajectory

RADIUS_M = 0.005
LENGTH_M = 0.6
YOUNG_PA = 1e5  # the flex rope's explicit stability limit at 2 ms (see max_stable_young_pa)
DENSITY = 1100.0
FRICTION = 0.6
NO_SHOTS = RecordOptions(screenshots=False)


def rope_scene(n: int = 40, start=(0.3, 0.0)) -> SceneSpec:
    """A straight rope along +x on the table (the shape_rope layout without distractors)."""
    pts = np.stack([np.linspace(start[0], start[0] + LENGTH_M, n), np.full(n, start[1]), np.full(n, RADIUS_M)], axis=1)
    mat = Material(model="rope", youngs_modulus_pa=YOUNG_PA, density_kg_m3=DENSITY, friction=FRICTION)
    rope = DeformableObject(
        name="rope", solver="pd", particles_m=tuple(map(tuple, pts)), radius_m=RADIUS_M, material=mat
    )
    return SceneSpec(deformables=(rope,))


def _wp(p, width, dur, yaw: float = 0.0) -> Waypoint:
    """A waypoint with the fingers pointing down, turned by ``yaw`` (rad) about world z."""
    q = geo.quat_multiply(geo.yaw_quat(yaw), np.array(DOWNWARD_QUAT_WXYZ))
    return Waypoint(
        pose=Pose(position=tuple(float(v) for v in p), quat_wxyz=tuple(q)),
        gripper_width_m=width,
        duration_s=dur,
    )


def grasp_and_pull_plan(end) -> list[Waypoint]:
    """Grasp the end, lift 4 cm, pull it 25 cm sideways and 10 cm back, lower, release, retreat."""
    end = np.asarray(end, float)
    grasp = end + [0, 0, 0.01]
    return [
        _wp(end + [0, 0, 0.08], 0.1, 0.8),
        _wp(grasp, 0.1, 0.8),
        _wp(grasp, 0.0, 0.4),
        _wp(grasp + [0, 0, 0.04], 0.0, 0.6),
        _wp(grasp + [-0.1, 0.25, 0.04], 0.0, 2.0),
        _wp(grasp + [-0.1, 0.25, 0.0], 0.0, 0.5),
        _wp(grasp + [-0.1, 0.25, 0.0], 0.1, 0.4),
        _wp(grasp + [-0.1, 0.25, 0.1], 0.1, 0.6),
    ]


def shape_rope_u_plan(end, other_end) -> list[Waypoint]:
    """Grab the free end and carry it round in an arc to lie 20 cm beside the other end: a U (6 actions).

    The gripper turns half a turn about z on the way, so the held end keeps pointing along the arc
    (without the turn the held tip ends up folded back on itself and springs open when released).
    """
    e, o = np.asarray(end, float), np.asarray(other_end, float)
    z = 0.01
    beside = o + [0.02, 0.2, 0]
    top = 0.5 * (e + beside) + [0.05, 0.12, 0.0]
    return [
        _wp(e + [0, 0, 0.08], 0.1, 0.8),  # approach above the free end
        _wp(e + [0, 0, z], 0.1, 0.8),  # descend
        _wp(e + [0, 0, z], 0.0, 0.4),  # close
        _wp(e + [-0.05, 0.15, 0.05], 0.0, 1.5, yaw=np.pi / 3),  # lift and start the arc
        _wp(top + [0, 0, 0.04], 0.0, 1.5, yaw=2 * np.pi / 3),  # over the top of the arc
        _wp(beside + [0, 0, z], 0.0, 1.5, yaw=np.pi),  # down beside the other end
        _wp(beside + [0, 0, z], 0.1, 0.4, yaw=np.pi),  # release
        _wp(beside + [0, 0, 0.1], 0.1, 0.6, yaw=np.pi),  # retreat
    ]


def flex_rope_follow(
    scene: SceneSpec, waypoints, dt_s: float = 0.002, young_pa: float | None = YOUNG_PA
) -> tuple[np.ndarray, float, int]:
    """Run the MuJoCo flex rope under the commanded trajectory; (final centreline (N, 3), wall s, steps)."""
    from simpact.sim.mujoco.flex_rope import add_flex_rope, flex_rope_centerline, flex_rope_vertex_body
    from simpact.sim.mujoco.gl import mujoco

    rope = scene.deformables[0]
    P = rope.points
    mass = DENSITY * np.pi * RADIUS_M**2 * float(np.sum(np.linalg.norm(np.diff(P, axis=0), axis=1)))
    spec = mujoco.MjSpec()
    spec.option.timestep = dt_s
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_EULER
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1, 1, 0.1], friction=[FRICTION, 0.005, 0.0001])
    g = scene.gripper
    tcp = spec.worldbody.add_body(name="tcp", mocap=True, pos=list(g.start.position), quat=list(g.start.quat_wxyz))
    tcp.add_site(name="tcp_site", size=[0.005, 0, 0])
    add_flex_rope(spec, "rope", P, RADIUS_M, mass, young_pa, damping=0.0, friction=rope.material.friction)
    for i in range(len(P)):
        spec.add_equality(
            name=f"hold_{i}", type=mujoco.mjtEq.mjEQ_CONNECT, name1=f"rope/flex_{i}", name2="tcp",
            objtype=mujoco.mjtObj.mjOBJ_BODY, active=False, solref=[0.004, 1.0],
        )  # fmt: skip
    model = spec.compile()
    data = mujoco.MjData(model)
    verts = [flex_rope_vertex_body(model, "rope", i) for i in range(len(P))]
    eq_ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_EQUALITY, f"hold_{i}") for i in range(len(P))]
    mujoco.mj_forward(model, data)
    traj = GripperTrajectory(g.start, g.start_width_m, waypoints)
    steps = int(round(traj.duration_s / dt_s)) + int(round(0.25 / dt_s))  # plus the planner rope's settle time
    thr = 2 * RADIUS_M + RopeConfig().grasp_margin_m
    rel = 2 * RADIUS_M + RopeConfig().release_margin_m
    w_prev = g.start_width_m
    wall0 = time.perf_counter()
    for k in range(1, steps + 1):
        p, q, w = traj.sample(min(k * dt_s, traj.duration_s))
        data.mocap_pos[0], data.mocap_quat[0] = p, q
        if w_prev > thr >= w:
            x = np.array(data.xpos[verts])
            inside = grasp_region(x, p, q, w_prev, RADIUS_M)
            R = np.array(data.xmat[model.body("tcp").id]).reshape(3, 3)
            for i in np.flatnonzero(inside):
                # anchor: the vertex origin in the vertex body, its current offset in the TCP body
                model.eq_data[eq_ids[i], 0:3] = 0.0
                model.eq_data[eq_ids[i], 3:6] = R.T @ (x[i] - p)
                data.eq_active[eq_ids[i]] = 1
        if w > rel:
            data.eq_active[eq_ids] = 0
        w_prev = w
        mujoco.mj_step(model, data)
    wall = time.perf_counter() - wall0
    return flex_rope_centerline(model, data, "rope"), wall, steps


def planner_rope_follow(scene: SceneSpec, waypoints, config: RopeConfig | None = None):
    sim = RopeSimulator(scene, config)
    ro = sim.rollout(sim.initial_state(), waypoints, NO_SHOTS)
    steps = int(round(ro.sim_time_s / sim.config.dt_s))
    return ro, steps


def lab_pull_plan(free_end, other_end, start_quat_wxyz) -> list[Waypoint]:
    """Grasp the free end, lift it 3 cm, pull it 15 cm sideways and 5 cm toward the fixed end, lower, release."""
    e, o = np.asarray(free_end, float), np.asarray(other_end, float)
    d = (o - e)[:2] / max(float(np.linalg.norm((o - e)[:2])), 1e-9)
    n = np.array([-d[1], d[0]])
    yaw = float(np.arctan2(d[1], d[0]))  # the jaws close across the rope
    g = np.array([e[0], e[1], 0.01])
    to = g + np.r_[0.15 * n + 0.05 * d, 0.0]
    return [
        _wp(g + [0, 0, 0.1], 0.1, 1.2, yaw),
        _wp(g, 0.1, 0.8, yaw),
        _wp(g, 0.0, 0.4, yaw),
        _wp(g + [0, 0, 0.03], 0.0, 0.5, yaw),
        _wp(to + [0, 0, 0.03], 0.0, 2.0, yaw),
        _wp(to, 0.0, 0.5, yaw),
        _wp(to, 0.1, 0.4, yaw),
        _wp(to + [0, 0, 0.1], 0.1, 0.6, yaw),
    ]


def lab_rope_agreement(seeds, park_hand: bool = False) -> dict:
    """The planner rope against the lab's own flex rope (elastic, clamped, randomized) on lab worlds.

    Per seed: perceive the lab observation (the planner's scene: rope particles, clamp, free end), then two
    plans, each simulated on the planner rope and executed in the lab, and the final centrelines compared:
    ``pull`` (grasp the free end, pull it 15 cm sideways, release) and ``u`` (the offline backend's default U:
    carry the free end round beside the fixed end). The planner rope gets the lab rope's true stiffness,
    friction, density and radius (the solvers' agreement alone); the U also with the material perception
    gives the planner (the offline physics table). ``park_hand``: the observation is taken with the hand raised
    clear of the camera's view (``TaskWorld.park_hand``), so that the rope is seen whole; the plans then start
    from there.
    """
    from simpact.actions.action2pose import action_to_waypoints
    from simpact.actions.parse import parse_sequence
    from simpact.lab import make
    from simpact.offline.plan import SceneView
    from simpact.offline.strategies.rope import RopeTask
    from simpact.planning.config import PlannerConfig
    from simpact.planning.context import perceived_free_ends, perceived_roles, scene_context
    from simpact.planning.session import perceive_scene
    from simpact.vlm.registry import get

    task, rows = RopeTask(), []
    for seed in seeds:
        row = {}
        for kind in ("pull", "u"):
            with make("shape_rope", seed=seed) as world:
                if park_hand:
                    world.park_hand()
                obs = world.observe()
                per = perceive_scene(obs, get("offline"))
                rope = per.scene.deformables[0]
                if kind == "u":
                    ctx = scene_context(per.scene, obs, roles=perceived_roles(per), free_ends=perceived_free_ends(per))
                    plan = task._plan(SceneView(ctx), world.instruction, dict(task.defaults))
                    wps = action_to_waypoints(
                        parse_sequence(plan.proposal("sample")["action_sequence"]),
                        obs.gripper,
                        workspace=per.scene.workspace,
                        limits=PlannerConfig().motion,
                    )
                else:
                    P = rope.points  # particle 0 is the free end (perception's rule)
                    wps = lab_pull_plan(P[0], P[-1], obs.gripper.pose.quat_wxyz)
                gt = world.ground_truth()["rope"]
                rho = gt["mass_kg"] / (np.pi * gt["radius_m"] ** 2 * gt["length_m"])
                true_mat = rope.material.model_copy(
                    update={"youngs_modulus_pa": gt["young_pa"], "friction": gt["friction"], "density_kg_m3": rho}
                )
                scenes = {
                    "true": per.scene.model_copy(
                        update={
                            "deformables": (rope.model_copy(update={"material": true_mat, "radius_m": gt["radius_m"]}),)
                        }
                    )
                }
                if kind == "u":
                    scenes["perceived"] = per.scene
                finals = {}
                for key, scene in scenes.items():
                    sim = RopeSimulator(scene)
                    finals[key] = sim.rope_points(
                        sim.rollout(sim.initial_state(), list(wps), NO_SHOTS).final_state, rope.name
                    )
                world.execute(list(wps))
                lab = world.deformable_points()["rope"]
            row.update({f"{kind}_{k}": centerline_distance_m(v, lab) for k, v in finals.items()})
        rows.append(row)

    def agg(key, f):
        return float(f([r[key] for r in rows]))

    p = "rope_vs_lab_flex_hand_parked" if park_hand else "rope_vs_lab_flex"
    return {
        f"{p}_seeds": f"{min(seeds)}-{max(seeds)}",
        f"{p}_pull_mean_m": agg("pull_true", np.mean),
        f"{p}_pull_max_m": agg("pull_true", np.max),
        f"{p}_u_mean_m": agg("u_true", np.mean),
        f"{p}_u_max_m": agg("u_true", np.max),
        f"{p}_u_perceived_material_mean_m": agg("u_perceived", np.mean),
    }


def run_rope_benchmarks(lab_seeds=range(100, 105)) -> dict:
    """Measure the planner rope and compare it with the MuJoCo flex rope; returns the figures."""
    out: dict = {}
    # 1. speed: 60-particle rope, a grasp-and-pull (gripper near the rope most of the time)
    scene60 = rope_scene(60)
    plan60 = grasp_and_pull_plan(scene60.deformables[0].points[-1])
    ro, steps = planner_rope_follow(scene60, plan60)
    out["rope_particles"] = 60
    out["rope_dt_s"] = RopeConfig().dt_s
    out["rope_iterations"] = RopeConfig().iterations
    out["rope_steps_per_s"] = steps / ro.wall_time_s
    out["rope_real_time_factor"] = ro.sim_time_s / ro.wall_time_s
    ro2, steps2 = planner_rope_follow(scene60, plan60, RopeConfig(dt_s=0.002))
    out["rope_steps_per_s_dt2ms"] = steps2 / ro2.wall_time_s
    out["rope_real_time_factor_dt2ms"] = ro2.sim_time_s / ro2.wall_time_s

    # 2. a full shape_rope rollout (grab the free end, arc it round into a U)
    P = scene60.deformables[0].points
    plan_u = shape_rope_u_plan(P[-1], P[0])
    t0 = time.perf_counter()
    sim = RopeSimulator(scene60)
    ro_u = sim.rollout(sim.initial_state(), plan_u, NO_SHOTS)
    out["rope_rollout_seconds"] = time.perf_counter() - t0
    out["rope_rollout_sim_seconds"] = ro_u.sim_time_s
    out["rope_rollout_ok"] = ro_u.ok
    m = rope_metrics(sim.rope_points(ro_u.final_state, "rope"))
    out["rope_u_ratio"] = m["ratio"]
    out["rope_u_success"] = m["is_u"]

    # 3. planner rope vs MuJoCo flex rope: the same straight 40-point rope, the same grasp-and-pull
    scene40 = rope_scene(40)
    plan40 = grasp_and_pull_plan(scene40.deformables[0].points[-1])
    ro40, _ = planner_rope_follow(scene40, plan40)
    pd_final = ro40.final_state.x_m
    # The lab's recommended flex rope has no elasticity (see flex_rope.py: with it, the vertices roll).
    flex_final, flex_wall, flex_steps = flex_rope_follow(scene40, plan40, young_pa=None)
    dist = np.linalg.norm(pd_final - flex_final, axis=1)
    out["rope_vs_flex_centerline_mean_m"] = float(dist.mean())
    out["rope_vs_flex_centerline_max_m"] = float(dist.max())
    out["flex_rope_steps_per_s"] = flex_steps / flex_wall
    out["flex_rope_real_time_factor"] = flex_steps * 0.002 / flex_wall
    el_final, el_wall, el_steps = flex_rope_follow(scene40, plan40, young_pa=YOUNG_PA)
    out["rope_vs_flex_elastic_centerline_mean_m"] = float(np.linalg.norm(pd_final - el_final, axis=1).mean())
    out["flex_elastic_rope_steps_per_s"] = el_steps / el_wall
    out["flex_rope_length_m"] = float(np.sum(np.linalg.norm(np.diff(flex_final, axis=0), axis=1)))
    out["pd_rope_length_m"] = float(np.sum(np.linalg.norm(np.diff(pd_final, axis=0), axis=1)))
    out["pd_rope_ratio_after_pull"] = rope_metrics(pd_final)["ratio"]
    out["flex_rope_ratio_after_pull"] = rope_metrics(flex_final)["ratio"]
    # 4. against the lab's own (elastic) flex rope on lab worlds: the acceptance figure is this one, with the
    # lab rope's material, since the question is whether the two solvers agree on the same rope.
    out.update(lab_rope_agreement(list(lab_seeds)))
    # The same with the planning image taken with the hand out of view: at the task's start pose the hovering
    # hand hides the rope's free end on two seeds in five (100 and 103), and no image says how long it is.
    out.update(lab_rope_agreement(list(lab_seeds), park_hand=True))
    out["rope_vs_inelastic_flex_centerline_mean_m"] = out.pop("rope_vs_flex_centerline_mean_m")
    out["rope_vs_inelastic_flex_centerline_max_m"] = out.pop("rope_vs_flex_centerline_max_m")
    out["rope_vs_flex_centerline_mean_m"] = out["rope_vs_lab_flex_pull_mean_m"]  # the acceptance figure
    return out


def main() -> None:
    from rich.console import Console
    from rich.table import Table

    res = run_rope_benchmarks()
    table = Table(title="Rope benchmarks (planner PD rope vs MuJoCo flex rope)")
    table.add_column("figure")
    table.add_column("value", justify="right")
    for k, v in res.items():
        table.add_row(k, f"{v:.4g}" if isinstance(v, float) else str(v))
    Console().print(table)
    print(json.dumps(res))


if __name__ == "__main__":
    main()
