"""Perception accuracy against ground truth: match perceived objects to true ones and measure their errors.

Pure functions on plain data, so the lab's ground truth (``world.ground_truth()``) and any other source can be
compared the same way. Perceived and true objects are matched by a Hungarian assignment on centre distance (a
perceived object named like the true one is preferred), gated at ``gate_m``. Errors per matched object:

- position: distance of the centres (rigid) or of the particle centroids (deformable), metres;
- yaw: degrees, modulo the shape's symmetry (90 for a square footprint box, 180 for other boxes, none for round
  shapes);
- size: the mean relative error of the three extents, the footprint's two sides compared sorted (a box's x/y
  labels are arbitrary); for a deformable whose record gives its world-axis body extents ``extent_m`` (grains given by
  their centres), those against the particles' body extents (centre extents plus one particle spacing);
- volume (deformables other than ropes): particle count times spacing cubed against the true volume;
- rope: the symmetric mean distance between the perceived and true centrelines, and the free end's error.

:func:`symmetric_chamfer_m` compares a perceived surface with a true mesh.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

from simpact.core import geometry as geo
from simpact.core.scene import SceneSpec


@dataclass(frozen=True)
class ObjectError:
    truth: str  # the true object's name
    perceived: str | None  # the matched perceived object's name, None if missed
    position_m: float | None = None
    yaw_deg: float | None = None
    size_rel: float | None = None
    volume_rel: float | None = None
    centreline_m: float | None = None
    free_end_m: float | None = None


@dataclass(frozen=True)
class SceneAccuracy:
    objects: tuple[ObjectError, ...]
    distractors_in_scene: tuple[str, ...]  # true distractor names a perceived object matched
    unmatched_perceived: tuple[str, ...]  # perceived objects matching nothing true

    def to_json(self) -> dict:
        return {
            "objects": [asdict(o) for o in self.objects],
            "distractors_in_scene": list(self.distractors_in_scene),
            "unmatched_perceived": list(self.unmatched_perceived),
        }


def _slug(s: str) -> str:
    return re.sub(r"[^a-z0-9\-]+", "_", s.lower()).strip("_")


def yaw_error_deg(yaw_a_rad: float, yaw_b_rad: float, period_deg: float) -> float:
    """|a - b| in degrees, modulo a symmetry period."""
    return float(abs((np.degrees(yaw_a_rad - yaw_b_rad) + period_deg / 2) % period_deg - period_deg / 2))


def size_error_rel(est_m: Sequence[float], true_m: Sequence[float]) -> float:
    """Mean relative error of the extents, footprint sides sorted (x/y labels are arbitrary)."""
    e, t = np.asarray(est_m, float), np.asarray(true_m, float)
    e = np.r_[np.sort(e[:2]), e[2]]
    t = np.r_[np.sort(t[:2]), t[2]]
    return float(np.mean(np.abs(e / t - 1)))


def _centreline_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric mean nearest-point distance between two polylines' samples (xy), metres."""
    return float(0.5 * (cKDTree(b[:, :2]).query(a[:, :2])[0].mean() + cKDTree(a[:, :2]).query(b[:, :2])[0].mean()))


def symmetric_chamfer_m(mesh_a, mesh_b, samples: int = 20000) -> float:
    """The symmetric Chamfer distance of two surfaces (trimesh meshes, one frame): the mean over both directions of
    the mean distance from points spread evenly over one surface to their nearest point on the other (both sampled
    with ``samples`` points, seeded; metres)."""
    import trimesh

    A, _ = trimesh.sample.sample_surface(mesh_a, samples, seed=1)
    B, _ = trimesh.sample.sample_surface(mesh_b, samples, seed=2)
    return points_chamfer_m(A, B)


def points_chamfer_m(A: np.ndarray, B: np.ndarray) -> float:
    """The symmetric Chamfer distance of two point samples (N, 3) and (M, 3) of surfaces in one frame: the mean of
    the two mean nearest-point distances, A to B and B to A (metres; infinite when either is empty)."""
    if len(A) == 0 or len(B) == 0:
        return float("inf")
    return float((cKDTree(B).query(A)[0].mean() + cKDTree(A).query(B)[0].mean()) / 2)


def truth_centre(rec: Mapping) -> np.ndarray:
    """The centre (3,) of a ground-truth record: a rigid object's pose, a container given by its footprint centre
    and size (``center_xy_m``, resting on the table: the lab's dustpan), or a deformable's particle centroid."""
    if rec["kind"] != "rigid":
        return np.asarray(rec["points_m"], float).mean(0)
    if "pose" in rec:
        return np.array(rec["pose"].position, float)
    return np.array([*rec["center_xy_m"], rec["size_m"][2] / 2], float)


def truth_yaw(rec: Mapping) -> float:
    """Yaw (rad) of a rigid ground-truth record (its pose, or ``yaw_rad``)."""
    if "pose" in rec:
        return float(geo.quat_to_rpy(np.array(rec["pose"].quat_wxyz))[2])
    return float(rec["yaw_rad"])


def compare(
    scene: SceneSpec,
    truth: Mapping[str, Mapping],
    distractors_xy_m: Mapping[str, Sequence[float]] = {},
    rope_free_end_m: Mapping[str, Sequence[float]] = {},
    gate_m: float = 0.08,
    distractor_gate_m: float = 0.04,
) -> SceneAccuracy:
    """Errors of a perceived ``scene`` against ``truth`` (name -> the lab's ground-truth record).

    ``truth`` records: rigid ``{"kind": "rigid", "shape", "size_m", "pose"}`` (or ``center_xy_m`` and ``yaw_rad`` in
    place of ``pose`` for a container resting on the table); deformable ``{"kind": "deformable", "points_m": (N, 3)}``
    with optional ``volume_m3``, ``extent_m`` (world-axis body extents) and, for ropes, ``free_end_m``.
    ``distractors_xy_m`` maps each distractor to its true (x, y); ``rope_free_end_m`` is the perceived free end per
    deformable (``PerceivedScene.rope_free_end``).
    """
    est: list[tuple[str, str, np.ndarray]] = [(o.name, "rigid", np.array(o.pose.position)) for o in scene.objects]
    est += [(d.name, "deformable", d.points.mean(0)) for d in scene.deformables]
    names = list(truth)

    centre = truth_centre

    big = 1e3
    cost = np.full((len(names), len(est)), big)
    for i, n in enumerate(names):
        c = centre(truth[n])
        for j, (en, ek, ec) in enumerate(est):
            if ek != truth[n]["kind"]:
                continue
            d = float(np.linalg.norm((ec - c)[:2]))
            if d < gate_m:
                cost[i, j] = d - (0.5 * gate_m if _slug(en) == _slug(n) else 0.0)
    rows, cols = linear_sum_assignment(cost) if len(est) and len(names) else ([], [])
    match = {names[i]: j for i, j in zip(rows, cols, strict=True) if cost[i, j] < big}
    rigid = {o.name: o for o in scene.objects}
    deform = {d.name: d for d in scene.deformables}
    out = []
    for n in names:
        rec = truth[n]
        if n not in match:
            out.append(ObjectError(n, None))
            continue
        en = est[match[n]][0]
        if rec["kind"] == "rigid":
            o = rigid[en]
            pos = float(np.linalg.norm(np.array(o.pose.position) - truth_centre(rec)))
            size = size_error_rel(o.size_m, rec["size_m"])
            yaw = None
            if rec["shape"] in ("box", "dustpan") and o.shape in ("box", "mesh"):
                gs = np.asarray(rec["size_m"], float)
                period = 90.0 if abs(gs[0] - gs[1]) < 0.05 * max(gs[0], gs[1]) else 180.0
                es = np.asarray(o.size_m, float)
                # The same box with its x/y labels swapped is the same box turned by 90 degrees.
                swap = np.pi / 2 if (es[0] > es[1]) != (gs[0] > gs[1]) and period == 180.0 else 0.0
                yaw = yaw_error_deg(geo.quat_to_rpy(np.array(o.pose.quat_wxyz))[2] + swap, truth_yaw(rec), period)
            out.append(ObjectError(n, en, position_m=pos, yaw_deg=yaw, size_rel=size))
        else:
            dobj = deform[en]
            X, G = dobj.points, np.asarray(rec["points_m"], float)
            pos = float(np.linalg.norm(X.mean(0) - G.mean(0)))
            ext_e, ext_t = np.ptp(X, axis=0), np.ptp(G, axis=0)
            if "extent_m" in rec:  # true world-axis body extents (grains given by their centres): the particles' too
                ext_e, ext_t = ext_e + 2 * dobj.radius_m, np.asarray(rec["extent_m"], float)
            size = size_error_rel(np.r_[np.sort(ext_e[:2])[::-1], ext_e[2]], np.r_[np.sort(ext_t[:2])[::-1], ext_t[2]])
            vol = cl = fe = None
            if dobj.solver == "pd" or "free_end_m" in rec:
                cl = _centreline_distance(X, G)
                if "free_end_m" in rec and en in rope_free_end_m:
                    fe = float(np.linalg.norm(np.asarray(rope_free_end_m[en])[:2] - np.asarray(rec["free_end_m"])[:2]))
                size = None  # a rope's extents depend on its layout, not on perception
            else:
                v_true = rec.get("volume_m3")
                if v_true is None and len(G) >= 4:
                    from scipy.spatial import ConvexHull

                    v_true = ConvexHull(G).volume
                if v_true:
                    vol = float(len(X) * (2 * dobj.radius_m) ** 3 / v_true - 1)
            out.append(
                ObjectError(n, en, position_m=pos, size_rel=size, volume_rel=vol, centreline_m=cl, free_end_m=fe)
            )
    matched = {est[j][0] for j in match.values()}
    leftover = [(en, ec) for en, _, ec in est if en not in matched]
    in_scene, unmatched = [], []
    for en, ec in leftover:
        near = [(float(np.hypot(*(np.asarray(xy) - ec[:2]))), dn) for dn, xy in distractors_xy_m.items()]
        near = [x for x in near if x[0] < distractor_gate_m]
        if near:
            in_scene.append(min(near)[1])
        else:
            unmatched.append(en)
    return SceneAccuracy(tuple(out), tuple(in_scene), tuple(unmatched))
