"""Sim-versus-world agreement, as the paper measures it: every simulated plan executed in the lab, both judged.

Every plan a planning run simulated (read with ``simpact.planning.rundir.planned_rollouts``) is executed in a
fresh lab world built from the run's seed, and the lab task's own success condition is applied both to the
rollout's final simulated state and to the world after execution, so that the comparison never involves the
VLM judge. Beside the confusion table it measures how far the simulated final state is from the world's
(``simpact.sim.measures``), everything mapped to the world frame first, in metres (docs/bench.md).
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from simpact.core import geometry as geo
from simpact.core.frames import TableFrame
from simpact.core.scene import SceneSpec
from simpact.core.types import Pose
from simpact.planning.rundir import is_planned, planned_rollouts, read_frame, read_scene, recorded_world_success
from simpact.sim.measures.distances import centerline_distance_m, chamfer_distance_m
from simpact.sim.measures.errors import footprint_side_error_m, match_objects, position_errors_m
from simpact.sim.protocol import Rollout
from simpact.worlds.protocol import Verdict

if TYPE_CHECKING:
    from simpact.lab.world import RigidTaskWorld

DEFORMABLE_TASKS = ("shape_rope", "shape_dough", "sweeping")


# --- results -------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Confusion:
    """Counts of (sim verdict, world verdict) pairs; ``agreement`` is the diagonal over the total."""

    sim_ok_world_ok: int = 0
    sim_ok_world_fail: int = 0
    sim_fail_world_ok: int = 0
    sim_fail_world_fail: int = 0

    @classmethod
    def of(cls, pairs: Iterable[tuple[bool, bool]]) -> Confusion:
        c = {(a, b): 0 for a in (True, False) for b in (True, False)}
        for sim, world in pairs:
            c[(bool(sim), bool(world))] += 1
        return cls(c[(True, True)], c[(True, False)], c[(False, True)], c[(False, False)])

    @property
    def total(self) -> int:
        return self.sim_ok_world_ok + self.sim_ok_world_fail + self.sim_fail_world_ok + self.sim_fail_world_fail

    @property
    def agreement(self) -> float | None:
        return (self.sim_ok_world_ok + self.sim_fail_world_fail) / self.total if self.total else None


@dataclass(frozen=True)
class PlanCheck:
    """One simulated plan against the world: both verdicts by the lab's condition, and the state errors."""

    task: str
    seed: int
    rollout_dir: str
    stage: str
    chosen: bool
    sim_success: bool | None  # None: the condition could not be applied (an object the check needs was not perceived)
    sim_reason: str
    world_success: bool
    world_reason: str
    rigid_error_m: float | None  # mean over matched task objects of |final position in sim - in world|, world frame
    rigid_error_max_m: float | None  # the largest of those (the object the plan moved, usually)
    shape_error_m: float | None  # deformables: centreline distance (rope), side error (dough), Chamfer (beans)
    world_seconds: float  # building the lab world and executing the plan
    recorded_world_success: bool | None = None  # the run's own world verdict for its executed (chosen) plan
    proposals: int = 1  # how many of the run's proposals were this plan

    def to_json(self) -> dict[str, Any]:
        return {k: (round(v, 5) if isinstance(v, float) else v) for k, v in self.__dict__.items()}


# --- where a bench keeps a run ---------------------------------------------------------------------------------
def bench_attempt_dir(bench_dir: str | Path, task: str, seed: int, method: str = "simpact", world: str = "lab") -> Path:
    """``attempt_1`` of a trial in a bench directory: the plan made from the world's initial observation."""
    return Path(bench_dir) / "runs" / world / task / method / f"seed_{seed}" / "attempt_1"


# --- matching perceived objects to the lab's bodies ------------------------------------------------------------
def match_scene_to_lab(scene: SceneSpec, frame: TableFrame, world: Any) -> dict[str, str]:
    """The perceived scene's rigid objects matched to the lab world's rigid objects (task objects and distractors)
    by their initial positions (world frame, xy): perception names objects its own way ("other_carton_0" for the
    lab's "carton_2"), so names are never compared. Call on a freshly built world."""
    perceived = {o.name: frame.pose_to_world(o.pose).position for o in scene.objects}
    lab = {o.name: world.object_pose(o.name).position for o in world.scene.objects}
    return match_objects(perceived, lab)


def axis_permutation(size_from: Sequence[float], size_to: Sequence[float]) -> np.ndarray:
    """A rotation P (a signed permutation, det +1) with ``R_to = R_from @ P`` re-expressing a box's body axes so
    that its axis j has, among its sizes, the rank that axis j of ``size_to`` has among those; the sizes in the
    new axes are ``abs(P.T) @ size_from``.

    The lab's checks read a box's axes by their role (pivoting: the red box's long axis is its x axis), while
    perception orders a fitted box's axes its own way. Axis x takes the sign flip a reflection would need: the
    checks read it only up to sign (pivoting takes ``abs``), whereas z is the upright axis of every tilt."""
    order_from, order_to = np.argsort(np.asarray(size_from, float)), np.argsort(np.asarray(size_to, float))
    perm = np.empty(3, int)
    perm[order_to] = order_from
    P = np.zeros((3, 3))
    P[perm, np.arange(3)] = 1.0
    if np.linalg.det(P) < 0:
        P[:, 0] *= -1.0
    return P


# --- the lab's condition on a simulated state -------------------------------------------------------------------
def simulated_rigid_verdict(
    world: RigidTaskWorld, scene: SceneSpec, frame: TableFrame, rollout: Rollout, names: Mapping[str, str]
) -> Verdict:
    """The lab task's own check (``verdict_on``) on the rollout's final simulated state (a MuJoCo rollout).

    ``world`` is a lab world of the task (only its check, camera and object shapes are used, never its state);
    ``scene`` the perceived scene that was simulated (planning frame); ``names`` perceived -> lab names
    (``match_scene_to_lab``). The check reads the planner's MuJoCo model in the final state, bodies renamed to the
    lab's names, poses in the world frame with box axes in the lab's order, and the perceived shapes (the
    simulation's own); contacts over the execution are the rollout's. Raises KeyError or ValueError when the check
    needs an object the perceived scene does not hold."""
    from simpact.sim.mujoco import MujocoSimulator
    from simpact.sim.mujoco.bodies import read_bodies

    lab_names = {o.name for o in world.scene.objects}
    rename = {o.name: names.get(o.name, o.name if o.name not in lab_names else f"sim_{o.name}") for o in scene.objects}
    axes: dict[str, np.ndarray] = {}
    objects = []
    for o in scene.objects:
        new = rename[o.name]
        update: dict[str, Any] = {"name": new, "pose": frame.pose_to_world(o.pose)}
        if new in lab_names and o.shape == "box" and world.scene.object(new).shape == "box":
            P = axis_permutation(o.size_m, world.scene.object(new).size_m)
            axes[new] = P
            update["size_m"] = tuple(float(v) for v in np.abs(P.T) @ np.asarray(o.size_m, float))
            R = geo.quat_to_matrix(np.asarray(update["pose"].quat_wxyz, float)) @ P
            update["pose"] = Pose(position=update["pose"].position, quat_wxyz=tuple(geo.matrix_to_quat(R)))
        objects.append(o.model_copy(update=update))
    # The model is built from the scene as simulated (planning frame, perceived names renamed: contacts are found
    # by body name); the check's scene holds the same objects in the world frame.
    sim_scene = scene.model_copy(
        update={"objects": tuple(o.model_copy(update={"name": rename[o.name]}) for o in scene.objects)}
    )
    contacts = {}
    for key, touched in rollout.contacts.items():
        a, _, b = key.partition("|")
        contacts[f"{rename.get(a, a)}|{rename.get(b, b)}"] = bool(touched)
        contacts[f"{rename.get(b, b)}|{rename.get(a, a)}"] = bool(touched)
    for a, b in world.contact_pairs():
        if f"{a}|{b}" not in contacts:
            raise KeyError(f"the rollout did not record contacts between {a} and {b}")
    sim = MujocoSimulator(sim_scene)
    try:
        sim.set_state(rollout.final_state)
        bodies = read_bodies(sim.model, sim.data, sim.index, contacts)
        poses = {n: _world_pose(sim.data, b, axes.get(n), frame) for n, b in sim.index.object_body.items()}
    finally:
        sim.close()
    scene_world = scene.model_copy(update={"objects": tuple(objects)})
    return world.verdict_on(replace(bodies, poses=poses), scene_world)


def _world_pose(data, body: int, axes: np.ndarray | None, frame: TableFrame) -> Pose:
    """A simulated body's pose in the world frame, its axes re-expressed by ``axes`` (``axis_permutation``)."""
    R = geo.quat_to_matrix(np.asarray(data.xquat[body], float)) @ (np.eye(3) if axes is None else axes)
    pose_table = Pose(
        position=tuple(float(v) for v in data.xpos[body]),
        quat_wxyz=tuple(float(v) for v in geo.matrix_to_quat(R)),
    )
    return frame.pose_to_world(pose_table)


def simulated_deformable_verdict(task: str, scene: SceneSpec, frame: TableFrame, rollout: Rollout) -> Verdict:
    """The lab's pure check of a deformable task on the rollout's final simulated particles (world frame)."""
    final = rollout.final
    if task == "shape_rope":
        from simpact.lab.tasks.shape_rope import rope_verdict

        return rope_verdict(_deformable_points(scene, frame, final, solver="pd", ordered=True))
    if task == "shape_dough":
        from simpact.lab.tasks.shape_dough import dough_verdict

        return dough_verdict(_deformable_points(scene, frame, final))
    if task == "sweeping":
        from simpact.lab.tasks.sweeping import sweep_verdict

        xy, yaw, depth, width, height = _simulated_box(scene, frame, final)
        return sweep_verdict(_deformable_points(scene, frame, final), xy, yaw, depth, width, height)
    raise KeyError(f"no deformable check for task '{task}'")


def _deformable_points(
    scene: SceneSpec, frame: TableFrame, snapshot, solver: str | None = None, ordered: bool = False
) -> np.ndarray:
    """The simulated particles (N, 3) of the scene's (first matching) deformable, world frame; a rope's in order."""
    cands = [d for d in scene.deformables if solver is None or d.solver == solver] or list(scene.deformables)
    if not cands:
        raise KeyError("the perceived scene holds no deformable object")
    o = snapshot.objects[cands[0].name]
    P = (
        o.particles_m
        if o.particles_m is not None
        else (o.centerline_m if ordered and o.centerline_m is not None else o.keypoints_m)
    )
    return frame.point_to_world(np.asarray(P, float))


def _simulated_box(scene: SceneSpec, frame: TableFrame, snapshot) -> tuple[np.ndarray, float, float, float, float]:
    """Centre (xy), yaw, inner depth and width and wall height of the perceived container (the purple box) at the
    end of the rollout, world frame; depth is along its open side's axis, as the lab's box frame has it."""
    boxes = [o for o in scene.objects if o.container is not None]
    if not boxes:
        raise KeyError("the perceived scene holds no container")
    o = boxes[0]
    s = snapshot.objects.get(o.name)
    pose = (
        Pose(position=tuple(float(v) for v in s.position_m), quat_wxyz=tuple(float(v) for v in s.quat_wxyz))
        if s is not None and s.kind == "rigid"
        else o.pose
    )
    pose = frame.pose_to_world(pose)
    R = geo.quat_to_matrix(np.asarray(pose.quat_wxyz, float))
    depth, width, height = (float(v) for v in o.size_m)
    axis = R[:, 0]
    if o.container is not None and o.container.open_side in ("+y", "-y"):
        depth, width, axis = width, depth, R[:, 1]
    return np.asarray(pose.position[:2]), float(np.arctan2(axis[1], axis[0])), depth, width, height


# --- state errors -------------------------------------------------------------------------------------------------
def rigid_position_errors_m(
    world: Any, frame: TableFrame, rollout: Rollout, names: Mapping[str, str]
) -> dict[str, float]:
    """Lab name -> distance between the rollout's final position and the world's (body origins, world frame), for
    every matched, movable task object."""
    final = rollout.final.objects
    simulated = {
        lab: frame.point_to_world(np.asarray(final[perceived].position_m, float))
        for perceived, lab in names.items()
        if lab in world.task_objects and not world.scene.object(lab).fixed and perceived in final
    }
    return position_errors_m(simulated, {lab: world.object_pose(lab).position for lab in simulated})


def deformable_shape_error_m(task: str, world: Any, scene: SceneSpec, frame: TableFrame, rollout: Rollout) -> float:
    """The simulated deformable against the lab's after execution: rope, the centreline distance; dough, the
    footprint side error (a Chamfer distance hides a 2 cm longer block: only its ends are far from the other);
    beans, the Chamfer distance."""
    lab = next(iter(world.deformable_points().values()))
    if task == "shape_rope":
        return centerline_distance_m(_deformable_points(scene, frame, rollout.final, solver="pd", ordered=True), lab)
    if task == "shape_dough":
        return footprint_side_error_m(_deformable_points(scene, frame, rollout.final), lab)
    return chamfer_distance_m(_deformable_points(scene, frame, rollout.final), lab)


# --- one run --------------------------------------------------------------------------------------------------
def check_run(task: str, seed: int, attempt_dir: str | Path, *, progress=None) -> tuple[PlanCheck, ...]:
    """Every rollout of one planning run, executed in a fresh lab world of ``seed`` and checked (see the module)."""
    from simpact.lab import make

    scene, frame = read_scene(attempt_dir), read_frame(attempt_dir)
    recorded = recorded_world_success(attempt_dir)
    out = []
    for pr in planned_rollouts(attempt_dir):
        t0 = time.perf_counter()
        with make(task, seed=seed) as world:
            names = match_scene_to_lab(scene, frame, world) if scene.objects else {}
            sim_ok, sim_reason = _sim_verdict(task, world, scene, frame, pr.rollout, names)
            execution = world.execute(list(frame.waypoints_to_world(pr.rollout.waypoints)))
            seconds = time.perf_counter() - t0
            v = execution.verdict
            world_ok = bool(v.success) if v is not None else False
            world_reason = v.reason if v is not None else (execution.failure or "no verdict")
            errs = rigid_position_errors_m(world, frame, pr.rollout, names) if task not in DEFORMABLE_TASKS else {}
            shape = None
            if task in DEFORMABLE_TASKS and scene.deformables:
                try:
                    shape = deformable_shape_error_m(task, world, scene, frame, pr.rollout)
                except (KeyError, ValueError):
                    shape = None
        check = PlanCheck(
            task,
            seed,
            pr.rollout_dir,
            pr.stage,
            pr.chosen,
            sim_ok,
            sim_reason,
            world_ok,
            world_reason,
            float(np.mean(list(errs.values()))) if errs else None,
            max(errs.values()) if errs else None,
            shape,
            seconds,
            recorded if pr.chosen else None,
            pr.proposals,
        )
        if progress is not None:
            progress(check)
        out.append(check)
    return tuple(out)


def _sim_verdict(
    task: str, world: Any, scene: SceneSpec, frame: TableFrame, rollout: Rollout, names: Mapping[str, str]
) -> tuple[bool | None, str]:
    """(success, reason) of the lab's condition on the simulated final state. A rollout the divergence guard
    stopped has no final state: a failure, as the planner counts it."""
    if not rollout.ok:
        return False, f"the rollout stopped: {rollout.failure}"
    try:
        if task in DEFORMABLE_TASKS:
            v = simulated_deformable_verdict(task, scene, frame, rollout)
        else:
            v = simulated_rigid_verdict(world, scene, frame, rollout, names)
    except (KeyError, ValueError) as exc:
        return None, f"the lab's check could not read the simulated state: {exc}"
    return bool(v.success), v.reason


# --- planning when no bench is given ------------------------------------------------------------------------------
def plan_run(task: str, seed: int, out_dir: str | Path, method: str = "simpact") -> Path:
    """Plan ``task`` at ``seed`` as ``simpact demo`` does (offline backend, the default planner configuration of
    ``method``), first attempt only, into ``out_dir`` in a bench's layout; an existing finished run is reused."""
    from simpact.lab import make
    from simpact.planning.config import PlannerConfig
    from simpact.planning.replan import ReplanConfig, plan_and_execute
    from simpact.vlm.registry import get

    attempt = bench_attempt_dir(out_dir, task, seed, method)
    if not is_planned(attempt):
        with make(task, seed=seed) as world:
            plan_and_execute(
                world,
                get("offline"),
                ReplanConfig(max_attempts=1, planner=PlannerConfig(variant=method)),
                run_dir=attempt.parent,
            )
    return attempt


# --- summaries -------------------------------------------------------------------------------------------------------
def confusion_of(checks: Iterable[PlanCheck]) -> Confusion:
    """The confusion counts of the checks whose simulated verdict could be measured."""
    return Confusion.of((c.sim_success, c.world_success) for c in checks if c.sim_success is not None)


def _mean(values: Iterable[float | None]) -> float | None:
    v = [x for x in values if x is not None]
    return float(np.mean(v)) if v else None


def summary_rows(checks: Sequence[PlanCheck], tasks: Sequence[str]) -> list[list]:
    """Table rows per task and overall: plans, the four cells, agreement, unmeasured sim verdicts, and the mean over
    plans of the rigid position error (mean over objects, and the worst object) and of the shape error, in cm."""
    rows = []
    for t in [*tasks, None]:
        cs = [c for c in checks if t is None or c.task == t]
        if not cs and t is not None:
            continue
        c = confusion_of(cs)
        a = c.agreement
        rigid, worst = _mean(x.rigid_error_m for x in cs), _mean(x.rigid_error_max_m for x in cs)
        shape = _mean(x.shape_error_m for x in cs)
        rows.append(
            [
                t or "all",
                len(cs),
                c.sim_ok_world_ok,
                c.sim_ok_world_fail,
                c.sim_fail_world_ok,
                c.sim_fail_world_fail,
                f"{100 * a:.0f} %" if a is not None else "-",
                sum(1 for x in cs if x.sim_success is None),
                _cm(rigid),
                _cm(worst),
                _cm(shape),
            ]
        )
    return rows


SUMMARY_HEADERS = [
    "task",
    "plans",
    "sim ok / world ok",
    "sim ok / world fail",
    "sim fail / world ok",
    "sim fail / world fail",
    "agreement",
    "sim unmeasured",
    "rigid err cm",
    "worst obj cm",
    "shape err cm",
]


def _cm(v: float | None) -> str:
    return "-" if v is None else f"{100 * v:.1f}"


def figures(checks: Sequence[PlanCheck], tasks: Sequence[str]) -> dict[str, Any]:
    """The figures for the JSON line: per task and overall counts, agreement, errors, replay checks."""
    out: dict[str, Any] = {}
    for t in [*tasks, None]:
        cs = [c for c in checks if t is None or c.task == t]
        if not cs and t is not None:
            continue
        p = f"{t}_" if t else "all_"
        c = confusion_of(cs)
        out.update(
            {
                f"{p}plans": len(cs),
                f"{p}proposals": sum(x.proposals for x in cs),
                f"{p}sim_ok_world_ok": c.sim_ok_world_ok,
                f"{p}sim_ok_world_fail": c.sim_ok_world_fail,
                f"{p}sim_fail_world_ok": c.sim_fail_world_ok,
                f"{p}sim_fail_world_fail": c.sim_fail_world_fail,
                f"{p}agreement": None if c.agreement is None else round(c.agreement, 4),
                f"{p}sim_unmeasured": sum(1 for x in cs if x.sim_success is None),
            }
        )
        rigid, worst = _mean(x.rigid_error_m for x in cs), _mean(x.rigid_error_max_m for x in cs)
        shape = _mean(x.shape_error_m for x in cs)
        if rigid is not None:
            out[f"{p}rigid_position_error_m_mean"] = round(rigid, 5)
            out[f"{p}rigid_position_error_worst_object_m_mean"] = round(worst or 0.0, 5)
        if shape is not None:
            out[f"{p}shape_error_m_mean"] = round(shape, 5)
        chosen = [x for x in cs if x.chosen and x.recorded_world_success is not None]
        out[f"{p}chosen_replays_matching_recorded"] = (
            f"{sum(x.world_success == x.recorded_world_success for x in chosen)}/{len(chosen)}"
        )
    out["world_seconds_mean"] = round(float(np.mean([c.world_seconds for c in checks])), 3) if checks else None
    return out
