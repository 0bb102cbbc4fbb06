"""Deformables benchmark: where a rollout's time goes, the MPM beside Taichi's, and a plan's simulation time.

Sections (each prints a table; the last line is one JSON object with every figure):

1. MPM rates: substeps/s and particle-updates/s of the dough squeeze and the bean sweep at the default
   resolution, each full rollout simulated exactly (every frame) and as the planner runs it (sleeping frames
   skipped), the task metric of both, and the numpy reference's rate.
2. MPM profile: a planner-like rollout (screenshots at the planner's size) split into setup, the tool's
   colliders, the solver, state readback, contacts, keypoints and screenshots; one substep split into
   particle-to-grid, the grid update, grid-to-particle and, inside them, the colliders, the constitutive
   update (return mapping and stress) and an SVD's cost for comparison (``simpact.sim.mpm.profile``).
3. Start-up: a fresh process importing what the rollout pool preloads, then Warp and the MPM kernels, with
   the kernel cache warm and cold.
4. Rope (projective dynamics): one rollout of a planned shape_rope plan under cProfile: the step, the
   snapshots' screenshots, the divergence checks.
5. Taichi: the same dough squeeze (same particles, grid, material, time step, tool frames) in a Taichi 1.7
   MLS-MPM on its multi-threaded CPU backend (``taichi_mpm.py``, ``pip install 'simpact[taichi]'``) and in
   simpact, in one run; substeps/s and particle-updates/s of both, and how far apart their final particles are.
6. Plans: ``simpact lab observe`` and ``simpact plan --vlm offline --k 10 --k-max 13`` on shape_dough,
   sweeping and shape_rope at each seed (default the evaluation seeds 100-102), in fresh processes (the pool's
   start-up and kernel loading count); the median of the runs' ``rollouts`` seconds (timings.json).

Run: ``python benchmarks/deformables_mpm.py [--json] [--device cpu|cuda] [--seeds 100-102] [--skip-plans]
[--skip-taichi] [--rope-run RUN_DIR]``. ``--device cuda`` runs sections 1, 2 and 5's simpact side on a GPU (the
parallel layout; the substep profile needs the fused layout and is skipped there); the plans pick the device
themselves ("auto").
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import pstats
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from simpact.bench import parse_seeds, print_figures, print_table  # noqa: E402
from simpact.sim.measures.particles import dough_side_ratio, fraction_inside_box  # noqa: E402
from simpact.sim.mpm import (  # noqa: E402
    MPMConfig,
    MPMSimulator,
    dough_scene,
    dough_squeeze_plan,
    sweep_plan,
    sweeping_scene,
)
from simpact.sim.mpm.numpy_reference import ToolFrame  # noqa: E402
from simpact.sim.protocol import RecordOptions  # noqa: E402

NO_SHOTS = RecordOptions(screenshots=False)
PLAN_TASKS = (("shape_dough", "dough"), ("sweeping", "sweeping"), ("shape_rope", "rope"))


def _metric(label: str, scene, x: np.ndarray) -> float:
    if label == "dough":
        return float(dough_side_ratio(x)["ratio"])
    box = scene.objects[0]
    return float(fraction_inside_box(x, box.pose.position[:2], box.size_m[:2], 0.0, box.size_m[2], 0.004))


def _substep_rate(sim: MPMSimulator, n: int) -> float:
    be = sim.make_backend(sim.initial_state(), np.zeros((0, 3)))
    be.run(2, sim.problem.dt_s, ToolFrame.empty())  # compile / warm up
    be.bad_count()
    t = time.perf_counter()
    be.run(n, sim.problem.dt_s, ToolFrame.empty())
    be.bad_count()  # synchronizes
    return n / (time.perf_counter() - t)


class _Recorder:
    """A solver backend that forwards ``run`` and keeps its frames (for the Taichi replay)."""

    def __init__(self, be):
        self.be, self.frames = be, []

    def run(self, n, dt, tools):
        self.frames.append((n, dt, tools))
        self.be.run(n, dt, tools)

    def __getattr__(self, name):
        return getattr(self.be, name)


class _RecordingSimulator(MPMSimulator):
    def make_backend(self, state, corners_m):
        self.recorder = _Recorder(super().make_backend(state, corners_m))
        return self.recorder


def mpm_rates(device: str) -> dict:
    out, rows = {}, []
    for label, scene, plan in (
        ("dough", dough_scene(), dough_squeeze_plan()),
        ("sweeping", sweeping_scene(), sweep_plan()),
    ):
        exact = MPMSimulator(scene, MPMConfig(device=device, sleep_speed_m_s=None))
        planner = MPMSimulator(scene, MPMConfig(device=device))
        n_p = len(exact.problem.mass_kg)
        rate = _substep_rate(exact, 200)
        res = {}
        for name, sim in (("exact", exact), ("planner", planner)):
            t = time.perf_counter()
            r = sim.rollout(sim.initial_state(), plan, NO_SHOTS)
            res[name] = (time.perf_counter() - t, r, sim.last_profile)
        np_rate = _substep_rate(MPMSimulator(scene, MPMConfig(backend="numpy")), 10)
        (w_e, r_e, p_e), (w_p, r_p, p_p) = res["exact"], res["planner"]
        m_e, m_p = _metric(label, scene, r_e.final_state.x_m), _metric(label, scene, r_p.final_state.x_m)
        rows.append(
            [
                label,
                n_p,
                exact.problem.dx_m * 1e3,
                round(rate),
                f"{rate * n_p:.3g}",
                round(w_e, 2),
                p_e.substeps,
                round(w_p, 2),
                p_p.substeps,
                p_p.asleep_substeps,
                round(m_e, 3),
                round(m_p, 3),
                round(np_rate, 1),
            ]
        )
        out.update(
            {
                f"{label}_particles": n_p,
                f"{label}_substeps_per_s": round(rate, 1),
                f"{label}_particle_updates_per_s": round(rate * n_p),
                f"{label}_rollout_seconds": round(w_p, 3),
                f"{label}_rollout_seconds_exact": round(w_e, 3),
                f"{label}_substeps": p_e.substeps,
                f"{label}_asleep_substeps": p_p.asleep_substeps,
                f"{label}_metric": round(m_p, 4),
                f"{label}_metric_exact": round(m_e, 4),
                f"{label}_ok": bool(r_p.ok and r_e.ok),
                f"{label}_numpy_substeps_per_s": round(np_rate, 1),
                f"{label}_warp_vs_numpy_speedup": round(rate / np_rate, 1),
            }
        )
        out["device"] = exact.device
    out["mpm_substeps_per_s"] = out["dough_substeps_per_s"]
    out["warp_vs_numpy_speedup"] = out["dough_warp_vs_numpy_speedup"]
    print_table(
        [
            "scene",
            "particles",
            "dx mm",
            "substeps/s",
            "p-upd/s",
            "exact s",
            "substeps",
            "planner s",
            "simulated",
            "asleep",
            "metric exact",
            "metric planner",
            "numpy sub/s",
        ],
        rows,
        title="MPM rates (metric: dough side ratio a/b, success <= 1.5; sweeping: fraction of beans in the box)",
    )
    return out


def mpm_profile(device: str) -> dict:
    from simpact.planning.config import RecordSettings
    from simpact.sim.mpm.problem import tool_boxes
    from simpact.sim.mpm.simulator import _frame

    out, rows, sub_rows = {}, [], []
    for label, scene, plan in (
        ("dough", dough_scene(), dough_squeeze_plan()),
        ("sweeping", sweeping_scene(), sweep_plan()),
    ):
        sim = MPMSimulator(scene, MPMConfig(device=device))
        record = RecordSettings().options(scene.object_names)
        sim.rollout(sim.initial_state(), plan[:1], record)  # the renderer and kernels loaded
        t = time.perf_counter()
        sim.rollout(sim.initial_state(), plan, record)
        wall = time.perf_counter() - t
        prof = sim.last_profile
        secs = dict(prof.seconds)
        secs["other"] = max(0.0, wall - sum(secs.values()))
        rows.append([label, round(wall, 2)] + [f"{secs[k]:.2f} ({100 * secs[k] / wall:.0f}%)" for k in secs])
        out.update({f"{label}_profile_{k}_s": round(v, 3) for k, v in secs.items()})
        out[f"{label}_profile_rollout_s"] = round(wall, 3)
        if sim.device != "cpu":
            continue
        from simpact.sim.mpm.profile import substep_profile

        # Mid-squeeze (mid-stroke): the state after the first waypoints, the tool where they left it, at rest.
        mid = sim.rollout(sim.initial_state(), plan[:3], NO_SHOTS).final_state
        be = sim.make_backend(mid, np.zeros((0, 3)))
        boxes = tool_boxes(
            sim.problem,
            mid.gripper_position_m,
            mid.gripper_quat_wxyz,
            mid.gripper_width_m,
            sim.tool,
            sim.config.include_palm,
        )
        frame = _frame(boxes, boxes, mid.gripper_quat_wxyz, mid.gripper_quat_wxyz, sim.problem.dt_s)
        sp = substep_profile(be, sim.problem.dt_s, frame, 100)
        total = sp["p2g"] + sp["grid_update"] + sp["g2p"]
        sub_rows.append(
            [
                label,
                round(total, 3),
                round(sp["p2g"], 3),
                round(sp["grid_update"], 3),
                round(sp["grid_collisions"], 3),
                round(sp["g2p"], 3),
                round(sp["push_out"], 3),
                round(sp["constitutive"], 3),
                round(sp["svd"], 3),
                int(sp["active_nodes"]),
                int(sp["grid_nodes"]),
            ]
        )
        out.update(
            {f"{label}_substep_{k}" + ("" if k.endswith("nodes") else "_ms"): round(v, 4) for k, v in sp.items()}
        )
    keys = ("setup", "tool", "solver", "readback", "contacts", "keypoints", "screenshots", "other")
    print_table(["scene", "rollout s", *keys], rows, title="MPM rollout profile (seconds, share of the rollout)")
    if sub_rows:
        print_table(
            [
                "scene",
                "substep ms",
                "p2g",
                "grid",
                "(colliders)",
                "g2p",
                "(push-out)",
                "(constitutive)",
                "one SVD each",
                "nodes touched",
                "grid nodes",
            ],
            sub_rows,
            title="MPM substep profile (ms; parenthesized parts are inside the stage before them)",
        )
    return out


def startup() -> dict:
    """Seconds a fresh process needs to import the pool's preloads, then Warp, then to load the MPM kernels."""
    code = (
        "import time; t0 = time.perf_counter()\n"
        "import simpact.sim.factory, simpact.sim.mujoco\n"
        "t1 = time.perf_counter()\n"
        "import warp as wp; from simpact.sim.mpm import warp_kernels, warp_solver; wp.init()\n"
        "t2 = time.perf_counter()\n"
        "wp.load_module(warp_kernels, device='cpu')\n"
        "t3 = time.perf_counter()\n"
        "print(t1 - t0, t2 - t1, t3 - t2)\n"
    )
    out, rows = {}, []
    for label, cache in (("warm", os.environ.get("WARP_CACHE_PATH")), ("cold", tempfile.mkdtemp(prefix="warp_cold_"))):
        env = dict(os.environ)
        if cache:
            env["WARP_CACHE_PATH"] = cache
        if label == "warm":  # fill the cache first
            subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, check=True)
        res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
        imp, warp_s, load = (float(v) for v in res.stdout.split())
        rows.append([label, round(imp, 2), round(warp_s, 2), round(load, 2)])
        out.update(
            {
                "startup_import_s": round(imp, 3),
                "startup_warp_init_s": round(warp_s, 3),
                f"startup_kernels_{label}_s": round(load, 3),
            }
        )
    print_table(
        ["kernel cache", "import simpact + MuJoCo s", "import + init Warp s", "load MPM kernels s"],
        rows,
        title="Start-up of a fresh worker process",
    )
    return out


def rope_profile(run_dir: Path) -> dict:
    from simpact.core.scene import SceneSpec
    from simpact.planning.config import RecordSettings
    from simpact.planning.rundir import load_rollout
    from simpact.sim.factory import make_simulator

    scene = SceneSpec.load(run_dir / "scene" / "scene.json")
    waypoints = load_rollout(sorted((run_dir / "rollouts").iterdir())[0]).waypoints
    sim = make_simulator(scene)
    record = RecordSettings().options(scene.object_names)
    sim.rollout(sim.initial_state(), waypoints[:1], record)
    pr = cProfile.Profile()
    t = time.perf_counter()
    pr.enable()
    r = sim.rollout(sim.initial_state(), waypoints, record)
    pr.disable()
    wall = time.perf_counter() - t
    cum = {}
    for (file, _line, fn), (_cc, _nc, _tt, ct, _callers) in pstats.Stats(pr).stats.items():  # type: ignore[attr-defined]
        if "sim/rope/simulator.py" in file.replace("\\", "/"):
            cum[fn] = cum.get(fn, 0.0) + ct
    parts = {
        "step": cum.get("_step", 0.0),
        "screenshots": cum.get("_render", 0.0),
        "snapshots_other": max(0.0, cum.get("_snapshot", 0.0) - cum.get("_render", 0.0)),
        "divergence_checks": cum.get("_diverged", 0.0),
    }
    parts["other"] = max(0.0, cum.get("rollout", wall) - sum(parts.values()))
    steps = int(round(r.sim_time_s / sim.config.dt_s))
    print_table(
        ["rollout s (profiled)", "steps", *parts],
        [[round(wall, 2), steps] + [f"{v:.2f} ({100 * v / wall:.0f}%)" for v in parts.values()]],
        title="Rope rollout profile (shape_rope plan, projective dynamics, cProfile)",
    )
    out = {f"rope_profile_{k}_s": round(v, 3) for k, v in parts.items()}
    out.update({"rope_profile_rollout_s": round(wall, 3), "rope_profile_steps": steps})
    return out


def taichi_side_by_side(device: str) -> dict:
    try:
        import taichi  # noqa: F401
    except ImportError:
        print("\nTaichi: not installed (pip install 'simpact[taichi]'); skipped")
        return {}
    from taichi_mpm import run_taichi_squeeze

    scene, plan = dough_scene(), dough_squeeze_plan()
    sim = _RecordingSimulator(scene, MPMConfig(device=device, sleep_speed_m_s=None))
    r = sim.rollout(sim.initial_state(), plan, NO_SHOTS)
    frames, grid = sim.recorder.frames, sim.recorder.be.g
    static = sim.recorder.be.static
    both = [(n, dt, _with_static(static, f)) for n, dt, f in frames]
    n_sub = sum(n for n, _, _ in frames)
    n_p = len(sim.problem.mass_kg)
    rates = []
    from simpact.sim.mpm.warp_solver import WarpMPM

    s0, cfg = sim.initial_state(), sim.config
    for _ in range(3):  # simpact replays the same frames on a fresh solver on the same grid, as Taichi does
        be = WarpMPM(sim.problem, grid, sim.device, cfg.max_speed_m_s, cfg.layout, cfg.warm_eigen)
        be.set_state(s0.x_m, s0.v_m_s, s0.C, s0.F, s0.plastic)
        t = time.perf_counter()
        for n, dt, f in frames:
            be.run(n, dt, f)
        be.bad_count()
        rates.append(n_sub / (time.perf_counter() - t))
    x_simpact = be.positions()
    threads = os.cpu_count() or 1
    ti = run_taichi_squeeze(sim.problem, grid, both, threads=threads)
    ti1 = run_taichi_squeeze(sim.problem, grid, both, threads=1) if threads > 1 else ti
    ti_rate, ti1_rate = ti["substeps"] / ti["seconds"], ti1["substeps"] / ti1["seconds"]
    s_rate = statistics.median(rates)
    gap_mm = float(np.abs(ti["x_m"] - x_simpact).max() * 1e3)
    shape = str(grid.shape)
    rows = [
        [
            "simpact (Warp, fused, 1 thread)",
            n_p,
            shape,
            n_sub,
            round(s_rate),
            f"{s_rate * n_p:.3g}",
            round(dough_side_ratio(x_simpact)["ratio"], 3),
        ],
        [
            f"Taichi 1.7 CPU ({threads} threads, dense grid)",
            n_p,
            shape,
            ti["substeps"],
            round(ti_rate),
            f"{ti_rate * n_p:.3g}",
            round(dough_side_ratio(ti["x_m"])["ratio"], 3),
        ],
    ]
    if threads > 1:
        rows.append(
            [
                "Taichi 1.7 CPU (1 thread, dense grid)",
                n_p,
                shape,
                ti1["substeps"],
                round(ti1_rate),
                f"{ti1_rate * n_p:.3g}",
                round(dough_side_ratio(ti1["x_m"])["ratio"], 3),
            ]
        )
    print_table(
        ["engine", "particles", "grid", "substeps", "substeps/s", "p-upd/s", "side ratio"],
        rows,
        title=f"Dough squeeze side by side (final particles {gap_mm:.3f} mm apart at most; rollout ok {r.ok})",
    )
    return {
        "taichi_substeps_per_s": round(ti_rate, 1),
        "simpact_substeps_per_s": round(s_rate, 1),
        "taichi_particle_updates_per_s": round(ti_rate * n_p),
        "simpact_particle_updates_per_s": round(s_rate * n_p),
        "simpact_vs_taichi": round(s_rate / ti_rate, 2),
        "taichi_threads": threads,
        "taichi_1thread_substeps_per_s": round(ti1_rate, 1),
        "simpact_vs_taichi_1thread": round(s_rate / ti1_rate, 2),
        "taichi_max_particle_gap_mm": round(gap_mm, 4),
        "taichi_grid_nodes": int(np.prod(grid.shape)),
    }


def _with_static(static: ToolFrame, f: ToolFrame) -> ToolFrame:
    return ToolFrame(
        *(
            np.concatenate([getattr(static, k), getattr(f, k)])
            for k in ("center_m", "R_world_box", "half_extents_m", "vel_m_s", "omega_rad_s", "friction", "inner_face")
        )
    )


def plans(seeds, root: Path) -> tuple[dict, dict[str, Path]]:
    exe = [sys.executable, "-m", "simpact.cli.main"]
    out, rows, runs = {}, [], {}
    for task, label in PLAN_TASKS:
        secs = []
        for seed in seeds:
            obs, run = root / f"obs_{task}_{seed}", root / f"run_{task}_{seed}"
            subprocess.run(
                exe + ["lab", "observe", task, "--seed", str(seed), "--out", str(obs), "--json"],
                check=True,
                capture_output=True,
            )
            t = time.perf_counter()
            subprocess.run(
                exe + ["plan", str(obs), "--vlm", "offline", "--k", "10", "--k-max", "13", "--out", str(run), "--json"],
                check=True,
                capture_output=True,
            )
            wall = time.perf_counter() - t
            timings = json.loads((run / "timings.json").read_text())
            n = len(list((run / "rollouts").iterdir()))
            secs.append(float(timings["rollouts"]))
            rows.append([task, seed, n, round(timings["rollouts"], 1), round(wall, 1)])
            runs.setdefault(task, run)
        out[f"{label}_plan_sim_s"] = round(statistics.median(secs), 2)
        out[f"{label}_plan_sim_runs_s"] = [round(s, 2) for s in secs]
    print_table(
        ["task", "seed", "rollouts", "rollouts s (timings.json)", "plan wall s"],
        rows,
        title="Simulation time of one simpact plan (K = 10, K_max = 13, offline backend)",
    )
    return out, runs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", action="store_true", help="(the last line is always the JSON object)")
    ap.add_argument("--device", default="cpu", help="the MPM's Warp device: cpu, cuda, cuda:N or auto")
    ap.add_argument("--seeds", default="100-102", help="plan seeds (N, A-B or a comma list)")
    ap.add_argument("--skip-plans", action="store_true")
    ap.add_argument("--skip-taichi", action="store_true")
    ap.add_argument("--out", default=None, help="where to keep the plans' observations and run directories")
    ap.add_argument(
        "--rope-run", default=None, help="a shape_rope run directory to profile (default: the first plan's)"
    )
    a = ap.parse_args()
    figures: dict = {}
    figures.update(mpm_rates(a.device))
    figures.update(mpm_profile(a.device))
    figures.update(startup())
    if not a.skip_taichi:
        figures.update(taichi_side_by_side(a.device))
    tmp = tempfile.TemporaryDirectory(prefix="deformables_mpm_") if a.out is None else None
    root = Path(a.out or tmp.name)  # type: ignore[union-attr]
    root.mkdir(parents=True, exist_ok=True)
    runs: dict[str, Path] = {}
    if not a.skip_plans:
        res, runs = plans(parse_seeds(a.seeds), root)
        figures.update(res)
    rope_run = Path(a.rope_run) if a.rope_run else runs.get("shape_rope")
    if rope_run is not None:
        figures.update(rope_profile(rope_run))
    else:
        print("\nRope profile: skipped (no shape_rope plan; pass --rope-run RUN_DIR)")
    print_figures(figures)


if __name__ == "__main__":
    main()
