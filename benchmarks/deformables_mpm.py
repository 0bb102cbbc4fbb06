"""MPM benchmark: substeps/s and particle-updates/s for the dough and sweeping scenes at the default
resolution, full shape_dough and sweeping rollout times, and Warp against the numpy reference.

Run: ``PYTHONPATH=src python benchmarks/deformables_mpm.py``. Prints a table, then one JSON line.
"""

from __future__ import annotations

import json
import time

import numpy as np

from simpact.sim.measures.particles import dough_side_ratio, fraction_inside_box
from simpact.sim.mpm import (
    MPMConfig,
    MPMSimulator,
    dough_scene,
    dough_squeeze_plan,
    sweep_plan,
    sweeping_scene,
)
from simpact.sim.protocol import RecordOptions

NO_SHOTS = RecordOptions(screenshots=False)


def _substep_rate(sim: MPMSimulator, n: int) -> float:
    s = sim.initial_state()
    be = sim.make_backend(s, np.zeros((0, 3)))
    from simpact.sim.mpm.numpy_reference import ToolFrame

    be.run(2, sim.problem.dt_s, ToolFrame.empty())  # compile / warm up
    be.bad_count()
    t = time.perf_counter()
    be.run(n, sim.problem.dt_s, ToolFrame.empty())
    be.bad_count()  # synchronizes
    return n / (time.perf_counter() - t)


def run_mpm_benchmarks() -> dict:
    out: dict = {}
    rows = []
    for label, scene, plan in (
        ("dough", dough_scene(), dough_squeeze_plan()),
        ("sweeping", sweeping_scene(), sweep_plan()),
    ):
        sim = MPMSimulator(scene, MPMConfig())
        n_p = len(sim.problem.mass_kg)
        rate = _substep_rate(sim, 200)
        t = time.perf_counter()
        r = sim.rollout(sim.initial_state(), plan, NO_SHOTS)
        wall = time.perf_counter() - t
        x = r.final_state.x_m
        if label == "dough":
            metric = dough_side_ratio(x)["ratio"]
        else:
            box = scene.objects[0]
            metric = fraction_inside_box(x, box.pose.position[:2], box.size_m[:2], 0.0, box.size_m[2], 0.004)
        np_rate = _substep_rate(MPMSimulator(scene, MPMConfig(backend="numpy")), 10)
        rows.append((label, n_p, rate, rate * n_p, wall, r.sim_time_s / sim.problem.dt_s, r.ok, metric, np_rate))
        out[f"{label}_rollout_seconds"] = round(wall, 3)
        out[f"{label}_particles"] = n_p
        out[f"{label}_substeps_per_s"] = round(rate, 1)
        out[f"{label}_particle_updates_per_s"] = round(rate * n_p)
        out[f"{label}_numpy_substeps_per_s"] = round(np_rate, 1)
        out[f"{label}_warp_vs_numpy_speedup"] = round(rate / np_rate, 1)
        out[f"{label}_metric"] = round(float(metric), 3)
        out[f"{label}_ok"] = r.ok
        out["device"] = sim.device
    out["mpm_substeps_per_s"] = out["dough_substeps_per_s"]
    out["warp_vs_numpy_speedup"] = out["dough_warp_vs_numpy_speedup"]
    print(
        f"{'scene':10s} {'particles':>9s} {'substeps/s':>10s} {'p-upd/s':>10s} {'rollout s':>9s} {'substeps':>8s} "
        f"{'ok':>4s} {'metric':>7s} {'numpy sub/s':>11s} {'speedup':>7s}"
    )
    for lab, n_p, rate, pu, wall, ns, ok, m, npr in rows:
        print(
            f"{lab:10s} {n_p:9d} {rate:10.1f} {pu:10.3g} {wall:9.2f} {ns:8.0f} {str(ok):>4s} {m:7.3f} {npr:11.1f} "
            f"{rate / npr:7.1f}"
        )
    print("metric: dough side ratio a/b (success <= 1.5); sweeping fraction of beans inside the box")
    return out


if __name__ == "__main__":
    print(json.dumps(run_mpm_benchmarks()))
