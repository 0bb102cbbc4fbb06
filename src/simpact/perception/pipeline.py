"""``perceive(observation) -> PerceivedScene``: the paper's CreateSim on the CPU, and the scene directory writer.

Steps: Q1 (which objects, rigid or deformable), segmentation, table plane, per rigid object a shape and pose
(``reconstruct``) and Q2; per deformable Q3 then Q4/Q5 and particles (``particles``). The scene's table top is
z = 0: if the fitted plane lies elsewhere (a calibration offset) the objects are re-referenced to it and the
offset is reported in ``warnings``. Each rigid object stands on its local support (a bin's floor, a raised part
of the table; ``segment.mask_support``), and a support no query names joins the scene ("support of <object>").
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import Field, ValidationError
from scipy.spatial import cKDTree

from simpact.core import geometry as geo
from simpact.core.frames import TableFrame
from simpact.core.observation import Observation
from simpact.core.scene import DeformableObject, GripperSpec, RigidObject, SceneSpec, Table
from simpact.core.types import GRIPPER_MAX_WIDTH_M, Frozen, Pose
from simpact.errors import PerceptionError, VLMError
from simpact.perception.frame import check_frame, estimate_table_frame
from simpact.perception.objects import ObjectQuery, ObjectsAnswer
from simpact.perception.occlusion import hidden_run
from simpact.perception.particles import fill_to_table, rope_centreline
from simpact.perception.physics import Clamp, fallback_answer, physical_parameters_many
from simpact.perception.reconstruct import PrimitiveReconstructor, Reconstructor, RigidFit
from simpact.perception.segment import (
    Plane,
    Segment,
    Segmenter,
    SegmenterConfig,
    TabletopSegmenter,
    is_rope_name,
    mask_support,
)
from simpact.vlm.protocol import VLMBackend, VLMRequest

MIN_SEGMENT_PX = 20  # fewer pixels are no object: neither a segment for a query nor a neighbour of a rope's end


class PerceptionConfig(Frozen):
    segmenter: SegmenterConfig = SegmenterConfig()
    mpm_spacing_m: float = Field(0.006, gt=0)  # from the MPM grid: dx / particles per axis
    rope_spacing_m: float = Field(0.012, gt=0)  # from the rope solver's segment length
    icp: bool = True
    max_table_offset_m: float = Field(0.005, ge=0)  # a larger |plane z| is reported
    max_table_tilt_deg: float = Field(2.0, ge=0)
    # Median of the depth over this many pixels square, within each object's mask, before fitting: the hull
    # extremes of raw D435-like noise (sigma 2-3 mm) make boxes about 1 cm too long along the view. Only for depth
    # at least this noisy on the table (``Plane.residual_m``): on clean depth (a benchmark's render) the window
    # mixes a small object's top with its sides (a 4 cm puck comes out 5 cm wide).
    depth_median_px: int = Field(5, ge=0)
    depth_median_min_noise_m: float = Field(0.0005, ge=0)


@dataclass(frozen=True)
class ObjectDiagnostics:
    name: str
    query: str  # the VLM's name ("pink bowl")
    kind: str
    role: str
    shape: str
    n_points: int
    mask_pixels: int
    score: float
    size_m: tuple[float, float, float] | None = None
    position_m: tuple[float, float, float] | None = None
    yaw_deg: float | None = None
    n_particles: int | None = None
    icp_rmse_m: float | None = None
    sources: tuple[tuple[str, str], ...] = ()
    note: str = ""
    # What it rests on: "table", another scene object's name (a bin it lies in), or "surface" (one not in the
    # scene), and that surface's height above the table (the object's bottom in the scene).
    support: str = "table"
    support_height_m: float = 0.0


@dataclass(frozen=True, eq=False)
class PerceivedScene:
    scene: SceneSpec
    objects: tuple[ObjectDiagnostics, ...]
    clamps: tuple[Clamp, ...]
    timings_s: dict[str, float]
    table_normal: tuple[float, float, float]
    table_offset_m: float
    warnings: tuple[str, ...] = ()
    queries: tuple[ObjectQuery, ...] = ()
    masks: dict[str, np.ndarray] = field(default_factory=dict)  # scene name -> (H, W) bool
    meshes: dict[str, object] = field(default_factory=dict)  # scene name -> trimesh (object frame)
    parts: dict[str, tuple] = field(default_factory=dict)
    fits: dict[str, RigidFit] = field(default_factory=dict)
    rope_free_end: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    rgb: np.ndarray | None = None
    frame: TableFrame = field(default_factory=TableFrame.identity)  # the scene's frame in the observation's world
    observation: Observation | None = None  # the observation as perceived, in the scene's (table) frame
    # rope name -> metres of table hidden from the camera beyond its free end (``occlusion.hidden_run``): the end
    # seen is then not the rope's end, and no length for the hidden part is guessed
    rope_hidden_end_m: dict[str, float] = field(default_factory=dict)

    def summary(self) -> dict:
        return {
            "objects": [asdict(o) for o in self.objects],
            "clamps": [asdict(c) for c in self.clamps],
            "timings_s": {k: round(v, 4) for k, v in self.timings_s.items()},
            "table_normal": [round(v, 5) for v in self.table_normal],
            "table_offset_m": round(self.table_offset_m, 5),
            "rope_free_end_m": {k: [round(x, 4) for x in v] for k, v in self.rope_free_end.items()},
            "rope_hidden_end_m": dict(self.rope_hidden_end_m),
            "warnings": list(self.warnings),
            "frame": self.frame.to_json(),
        }


def masked_median_depth(depth_m: np.ndarray, mask: np.ndarray, k: int = 5) -> np.ndarray:
    """Depth (H, W) where each masked pixel takes the median of the valid masked depths in its k x k window.

    Only the object's own pixels enter its median, so edges do not pull points towards the background; outside
    the mask the depth is unchanged. On a planar face the median of a depth ramp is unbiased.
    """
    out = np.array(depth_m, float, copy=True)
    if k < 2 or not mask.any():
        return out
    rows, cols = np.nonzero(mask)
    r0, r1, c0, c1 = rows.min(), rows.max() + 1, cols.min(), cols.max() + 1
    h = k // 2
    crop = np.where(
        mask[r0:r1, c0:c1] & np.isfinite(out[r0:r1, c0:c1]) & (out[r0:r1, c0:c1] > 0), out[r0:r1, c0:c1], np.nan
    )
    padded = np.pad(crop, h, constant_values=np.nan)
    win = np.lib.stride_tricks.sliding_window_view(padded, (2 * h + 1, 2 * h + 1))  # (h, w, k, k)
    sel = mask[r0:r1, c0:c1]
    med = np.nanmedian(win[sel].reshape(int(sel.sum()), -1), axis=1)
    block = out[r0:r1, c0:c1]
    block[sel] = np.where(np.isfinite(crop[sel]), med, block[sel])
    return out


def object_points(observation: Observation, mask: np.ndarray, median_px: int) -> np.ndarray:
    """World points (N, 3) of the valid masked pixels, the depth first median-filtered within the mask."""
    import warnings as _w

    with _w.catch_warnings():
        _w.simplefilter("ignore", RuntimeWarning)  # all-NaN windows keep their raw depth
        depth = masked_median_depth(observation.depth_m, mask, median_px)
    rows, cols = np.nonzero(mask)
    z = depth[rows, cols]
    ok = np.isfinite(z) & (z > 0)
    K = observation.camera.intrinsics
    u, v = cols[ok] + 0.5, rows[ok] + 0.5  # pixel centres, as Observation.points_world
    Pc = np.column_stack([(u - K.cx) * z[ok] / K.fx, (v - K.cy) * z[ok] / K.fy, z[ok]])
    T = observation.camera.T
    return Pc @ T[:3, :3].T + T[:3, 3]


def container_points(
    observation: Observation, mask: np.ndarray, plane: Plane, split_m: float, median_px: int
) -> np.ndarray:
    """World points (N, 3) of an open container's mask, its table-level part (at most ``split_m`` above the table
    plane: a floor, a ramp) median-filtered apart from the rest (walls, wings), so that a wall top's median does not
    take in the floor beside it."""
    P = observation.points_world().reshape(-1, 3)
    ok = np.isfinite(P[:, 2])
    low = np.zeros(len(P), bool)
    low[ok] = plane.height(P[ok]) <= split_m
    low = mask & low.reshape(mask.shape)
    return np.vstack([object_points(observation, mask & ~low, median_px), object_points(observation, low, median_px)])


def identify_objects(observation: Observation, vlm: VLMBackend | None) -> tuple[ObjectsAnswer, str]:
    """Q1 through the VLM (role "objects"), or through the default backend (the offline stand-in) without one;
    unusable replies fall back to the default backend too."""
    req = VLMRequest(
        role="objects",
        system="You identify the objects a robot instruction involves, for building a physics simulation.",
        text=(
            f"Identify the objects that need to be manipulated from '{observation.instruction}', and any object "
            "the task needs as support, obstacle or reference. For each, determine whether to use a rigid or "
            "deformable object simulator based on the object's material, and for rigid ones the closest shape "
            "among box, open_box (container), cylinder, sphere, bowl, mesh. Name objects by colour and noun. "
            "A plural reference such as 'the others' is one entry with plural=true, named like 'other cartons', "
            "with similar_to naming the object whose kind its members share."
        ),
        images=(observation.rgb,),
        schema=ObjectsAnswer,
        context={"instruction": observation.instruction},
    )
    if vlm is None:
        return fallback_answer(req, ObjectsAnswer), "offline"  # type: ignore[return-value]
    try:
        reply = vlm.complete(req)
    except VLMError as exc:
        return fallback_answer(req, ObjectsAnswer), f"offline-fallback: backend failed ({exc})"  # type: ignore[return-value]
    if isinstance(reply.parsed, ObjectsAnswer):
        return reply.parsed, "vlm"
    try:
        return ObjectsAnswer.model_validate_json(reply.text), "vlm"
    except (ValidationError, ValueError):
        return fallback_answer(req, ObjectsAnswer), "offline-fallback: reply not usable"  # type: ignore[return-value]


def rope_end_supports(
    observation: Observation,
    queries: tuple[ObjectQuery, ...],
    segs,
    ts,
    touch_m: float = 0.04,
) -> tuple[tuple[ObjectQuery, ...], tuple]:
    """Support queries and segments for objects holding a rope's end.

    "The free end" in the instruction implies that the other end is held: every unclaimed object resting on the table
    (seen below 5 cm) whose points come within ``touch_m`` (xy) of a rope end becomes a support named "clamp" (a heavy
    block holding the rope; 4 cm, since a tall holder hides the rope just beside it). Without that phrase nothing is
    added.
    """
    from simpact.perception.segment import Segment

    if "free end" not in observation.instruction.lower():
        return (), ()
    claimed = {j for v in ts.assignment.values() for j in v}
    H, W = observation.depth_m.shape
    out_q: list[ObjectQuery] = []
    out_s: list[Segment] = []
    for q in queries:
        if q.kind != "deformable" or not is_rope_name(q.name) or q.name not in ts.assignment:
            continue
        pts = np.vstack([ts.clusters[j].points_world for j in ts.assignment[q.name]])
        ends = rope_centreline(pts, 0.012, 0.0).points_m[[0, -1], :2]
        for c in ts.clusters:
            if c.index in claimed or c.base_m > 0.05:  # not the gripper hanging above
                continue
            if float(cKDTree(c.points_world[:, :2]).query(ends)[0].min()) < touch_m:
                mask = np.zeros(H * W, bool)
                mask[c.pixel_index] = True
                name = "clamp" if not out_q else f"clamp_{len(out_q)}"
                out_q.append(ObjectQuery(name=name, kind="rigid", shape="box", role="support"))
                out_s.append(Segment(name, mask.reshape(H, W), 1.0))
                claimed.add(c.index)
    return tuple(out_q), tuple(out_s)


def surface_supports(
    observation: Observation, queries: tuple[ObjectQuery, ...], segs, ts, cfg: SegmenterConfig, wall_m: float = 0.015
) -> tuple[tuple[ObjectQuery, ...], tuple]:
    """Support queries and segments for the surfaces rigid objects rest on that no query names (the bin a can lies
    in when the instruction does not mention it), so the simulated object has its floor under it.

    The support is the tabletop cluster holding most of the surface's points (``segment.mask_support``) when no
    segment covers it yet; it is named "support of <object>", an open box (fixed) when it rises more than
    ``wall_m`` above the surface (a bin's walls), else a box (a raised platform).
    """
    from simpact.perception.segment import Segment

    H, W = observation.depth_m.shape
    owner = np.full(H * W, -1)
    for c in ts.clusters:
        owner[c.pixel_index] = c.index
    taken = np.zeros(H * W, bool)
    for sg in segs:
        taken |= sg.mask.ravel()
    by_name = {q.name: q for q in queries}
    out_q, out_s = [], []
    for sg in segs:
        q = by_name.get(sg.name)
        if q is None or q.kind != "rigid" or q.role == "support" or sg.mask.sum() < 20:
            continue
        level, pix = mask_support(observation, ts.plane, sg.mask, cfg, ts.robot_pixels)
        own = owner[pix]
        if level == 0.0 or (own >= 0).sum() <= 0.5 * len(pix):
            continue
        c = ts.clusters[int(np.bincount(own[own >= 0]).argmax())]
        if taken[c.pixel_index].mean() > 0.5:
            continue  # already in the scene (a named bin, or another object's support)
        mask = np.zeros(H * W, bool)
        mask[c.pixel_index] = True
        taken |= mask
        name = f"support of {q.name}"[:60]
        shape = "open_box" if c.height_m > level + wall_m else "box"
        out_q.append(ObjectQuery(name=name, kind="rigid", shape=shape, role="support"))
        out_s.append(Segment(name, mask.reshape(H, W), 1.0))
    return tuple(out_q), tuple(out_s)


def _support_owner(pixels: np.ndarray, masks: dict[str, np.ndarray], own: str) -> str:
    """The scene object whose mask holds most of a support's pixels, else "surface" (a support not in the scene)."""
    best, best_n = "surface", 0
    for name, m in masks.items():
        n = int(m.ravel()[pixels].sum()) if name != own else 0
        if n > best_n:
            best, best_n = name, n
    return best if best_n > 0.5 * len(pixels) else "surface"


def _extend_under_holder(
    X: np.ndarray, spacing_m: float, holders: list[RigidObject], reach_m: float = 0.04
) -> np.ndarray:
    """The rope (free end first) continued along its last tangent under the fixed object it runs into, until one
    particle lies inside that object's footprint: the visible rope stops at the holder's face, the rope does not."""
    for o in holders:
        R = geo.quat_to_matrix(np.array(o.pose.quat_wxyz))[:2, :2]
        half = np.array(o.size_m[:2]) / 2

        def inside(p):
            return bool(np.all(np.abs((p[:2] - o.pose.position[:2]) @ R) < half))  # noqa: B023 - used in this iteration only

        t = X[-1, :2] - X[-2, :2]
        t = t / max(float(np.linalg.norm(t)), 1e-9)
        added = []
        p = X[-1].copy()
        for _ in range(int(reach_m / spacing_m)):
            p = p.copy()
            p[:2] += spacing_m * t
            added.append(p)
            if inside(p):
                return np.vstack([X, added])
    return X


def perceive(
    observation: Observation,
    vlm: VLMBackend | None = None,
    config: PerceptionConfig | None = None,
    segmenter: Segmenter | None = None,
    reconstructor: Reconstructor | None = None,
    frame: TableFrame | None = None,
    queries: Sequence[ObjectQuery] | None = None,
) -> PerceivedScene:
    """Build the simulation scene from one observation (see the module docstring).

    The scene is in the planning (table) frame: ``frame`` (measured from the depth when not given; the planner
    passes the identity for an observation it has already moved into that frame). ``PerceivedScene.frame`` and
    ``observation`` say which frame and how the observation looked in it. ``queries`` gives Q1's answer (the
    task objects) directly; without it Q1 asks ``vlm`` (or the offline stand-in)."""
    cfg = config or PerceptionConfig()
    timings: dict[str, float] = {}
    warnings: list[str] = []
    frame = frame if frame is not None else estimate_table_frame(observation)
    observation = frame.observation_to_table(observation)
    check_frame(observation, frame)
    t0 = time.perf_counter()
    if queries is not None:
        queries = tuple(ObjectsAnswer(objects=list(queries)).objects)  # validated as a Q1 reply would be
        q1_source = "given"
    else:
        answer, q1_source = identify_objects(observation, vlm)
        queries = tuple(answer.objects)
    timings["objects_q1"] = time.perf_counter() - t0

    t = time.perf_counter()
    tabletop = TabletopSegmenter(cfg.segmenter)
    segs = (segmenter or tabletop).segment(observation, queries)
    # The table plane comes from the tabletop segmenter; a plug-in segmenter still needs it for heights.
    ts = tabletop.last_scene
    if ts is None:
        from simpact.perception.segment import find_clusters

        ts = find_clusters(observation, cfg.segmenter)
    timings["segmentation"] = time.perf_counter() - t
    plane = ts.plane
    table_z = float(np.median(plane.z_at(np.array([observation.gripper.pose.position[:2]]))))
    if abs(plane.offset_m / plane.normal[2]) > cfg.max_table_offset_m:
        warnings.append(
            f"table plane found at z={plane.offset_m / plane.normal[2]:+.4f} m, expected 0: check "
            "T_world_cam; objects were placed on the fitted plane and shifted so it is z = 0"
        )
    if plane.tilt_deg > cfg.max_table_tilt_deg:
        warnings.append(f"table plane is tilted {plane.tilt_deg:.1f} deg from horizontal: check T_world_cam")
    dz = float(plane.offset_m / plane.normal[2])
    del table_z

    extra_q, extra_s = rope_end_supports(observation, queries, segs, ts)
    queries, segs = queries + extra_q, tuple(segs) + extra_s
    extra_q, extra_s = surface_supports(observation, queries, segs, ts, cfg.segmenter)
    queries, segs = queries + extra_q, tuple(segs) + extra_s
    P_all = observation.points_world().reshape(-1, 3)
    items: list[tuple[ObjectQuery, Segment, str]] = []  # (query, segment, scene name)
    for q in queries:
        found = [sg for sg in segs if sg.name == q.name and sg.mask.sum() >= MIN_SEGMENT_PX]
        if not found:
            msg = f"no segment found for '{q.name}'"
            if q.role == "manipulated":
                seen = len(ts.clusters)
                raise PerceptionError(
                    f"{msg} ({seen} clusters above the table): check the instruction's object "
                    "names, the camera view, or pass a foundation segmenter"
                )
            warnings.append(msg + f" (role {q.role}); left out of the scene")
            continue
        if q.plural:
            found.sort(key=lambda sg: -1 if sg.member is None else sg.member)
            items += [(q, sg, q.member_name(k)) for k, sg in enumerate(found)]
        else:
            items.append((q, max(found, key=lambda sg: sg.score), q.scene_name))
    rec = reconstructor or PrimitiveReconstructor(icp=cfg.icp)
    cam_pos = observation.camera.T[:3, 3]
    rigid: list[RigidObject] = []
    deform: list[DeformableObject] = []
    diags: list[ObjectDiagnostics] = []
    clamps: list[Clamp] = []
    masks: dict[str, np.ndarray] = {}
    meshes: dict[str, Any] = {}
    parts: dict[str, tuple] = {}
    fits: dict[str, RigidFit] = {}
    free_ends: dict[str, tuple[float, float, float]] = {}
    hidden_ends: dict[str, float] = {}
    t_rec = t_part = t_phys = 0.0
    items.sort(key=lambda it: it[0].kind != "rigid")  # rigid first: a rope's holder shapes its fixed end
    median_px = cfg.depth_median_px if plane.residual_m >= cfg.depth_median_min_noise_m else 0
    supports = {
        name: mask_support(observation, plane, seg.mask, cfg.segmenter, ts.robot_pixels)
        for q, seg, name in items
        if q.kind == "rigid"
    }
    masks_all = {name: seg.mask for _, seg, name in items}
    t = time.perf_counter()  # the objects' questions concurrently, a plural group's members asked once
    physics = physical_parameters_many([q for q, _, _ in items], vlm, observation.rgb, observation.instruction)
    t_phys = time.perf_counter() - t
    for q, seg, name in items:
        if median_px >= 2 and q.shape == "open_box":  # floor and ramp filtered apart from the walls
            pts = container_points(observation, seg.mask, plane, cfg.segmenter.above_table_m, median_px)
        elif median_px >= 2:
            pts = object_points(observation, seg.mask, median_px)
        else:
            pts = P_all[seg.mask.ravel()]
        pts = pts[np.isfinite(pts[:, 2])]
        masks[name] = seg.mask
        phys = physics[q.name]
        clamps.extend(phys.clamps)
        # Re-reference to the table top under this object (the reconstruction stood it on exactly this height),
        # so every object's bottom is at z = 0 in the scene even on a slightly tilted fitted plane.
        shift = np.array([0.0, 0.0, -float(np.median(plane.z_at(pts[:, :2])))])
        if q.kind == "rigid":
            # The object stands on its local support (a bin's floor, a raised part of the table), not the table.
            sup_h, sup_pix = supports[name]
            on = Plane(plane.normal, plane.offset_m + sup_h, plane.inlier_fraction, plane.residual_m)
            t = time.perf_counter()
            fit = rec.reconstruct(pts, q.shape, on, cam_pos, None)
            t_rec += time.perf_counter() - t
            support = "table" if sup_h == 0.0 else _support_owner(sup_pix, masks_all, name)
            if support == "surface":
                warnings.append(
                    f"'{q.name}' rests on a surface {sup_h * 100:.1f} cm above the table that is not in "
                    "the scene (it was not seen as a cluster): the simulated object will drop onto the "
                    "table; name its support among the objects"
                )
            T = fit.T_world_obj.copy()
            T[:3, 3] += shift
            fits[name] = fit
            mesh_file: str | None = None
            part_files: tuple[str, ...] = ()
            if fit.mesh is not None:
                meshes[name] = fit.mesh
                mesh_file = f"meshes/{name}.obj"
                if fit.convex_parts:
                    parts[name] = fit.convex_parts
                    part_files = tuple(f"meshes/{name}_part{i}.obj" for i in range(len(fit.convex_parts)))
            rgb = tuple(float(v) for v in np.median(observation.rgb[seg.mask], axis=0) / 255.0)
            rigid.append(
                RigidObject(
                    name=name,
                    shape=fit.shape,
                    size_m=tuple(float(v) for v in fit.size_m),
                    pose=Pose.from_matrix(T),
                    mass_kg=phys.mass_kg,
                    friction=phys.friction,
                    com_offset_m=phys.com_offset_m,
                    mesh_file=mesh_file,
                    convex_parts=part_files,
                    fixed=(q.role == "support" and q.shape == "open_box"),
                    rgba=(*rgb, 1.0),
                    wall_thickness_m=min(0.006, 0.2 * float(min(fit.size_m[0], fit.size_m[2]))),
                    container=fit.container.spec() if fit.container is not None else None,
                )
            )
            diags.append(
                ObjectDiagnostics(
                    name,
                    q.name,
                    q.kind,
                    q.role,
                    fit.shape,
                    len(pts),
                    int(seg.mask.sum()),
                    seg.score,
                    size_m=geo.vec3(fit.size_m, 4),
                    position_m=geo.vec3(T[:3, 3], 4),
                    yaw_deg=round(float(np.degrees(geo.matrix_to_rpy(T[:3, :3])[2])), 2),
                    icp_rmse_m=None if not np.isfinite(fit.icp_rmse_m) else round(fit.icp_rmse_m, 5),
                    sources=phys.sources,
                    note=fit.note,
                    support=support,
                    support_height_m=round(sup_h, 4),
                )
            )
        else:
            t = time.perf_counter()
            rgb = tuple(float(v) for v in np.median(observation.rgb[seg.mask], axis=0) / 255.0)
            if phys.solver == "pd":
                # Other objects, for the free-end rule: a crumb of a few points (a shaded bit of the rope itself,
                # under the 20 pixels any segment needs) is none: with the hand out of view (shape_rope seed 30)
                # one near the free end outweighed the clamp at the held end.
                others = np.vstack(
                    [
                        c.points_world
                        for c in ts.clusters
                        if len(c.pixel_index) >= MIN_SEGMENT_PX
                        and not np.isin(c.pixel_index, np.flatnonzero(seg.mask.ravel())).any()
                    ]
                    or [np.zeros((0, 3))]
                )
                cl = rope_centreline(
                    pts,
                    cfg.rope_spacing_m,
                    float(np.median(plane.z_at(pts[:, :2]))),
                    others,
                    np.array(observation.gripper.pose.position),
                )
                X, radius, note = (
                    cl.points_m + shift,
                    min(cl.radius_m, 0.45 * cfg.rope_spacing_m),
                    f"rope length {cl.length_m:.3f} m; particle 0 is the free end ({cl.rule})",
                )
                # whatever holds the rope (its weight pins it in the solver, not a name or a flag)
                X = _extend_under_holder(X, cfg.rope_spacing_m, rigid)
                free_ends[name] = geo.vec3(X[0])
                run = hidden_run(X[0], X[0] - X[min(3, len(X) - 1)], observation)
                if run.hidden:
                    hidden_ends[name] = round(run.length_m, 3)
                    note += f"; the free end runs out of sight ({run.length_m * 100:.0f} cm of table hidden beyond it)"
                    warnings.append(
                        f"the free end of '{q.name}' runs out of sight behind something nearer the camera (the "
                        f"gripper?): {run.length_m * 100:.0f} cm of table beyond it is hidden, so the rope may be "
                        "longer than seen and its end elsewhere; observe with the arm clear of the camera's view"
                    )
            else:
                X = fill_to_table(pts, cfg.mpm_spacing_m, float(np.median(plane.z_at(pts[:, :2])))) + shift
                radius, note = cfg.mpm_spacing_m / 2, f"height-map fill, spacing {cfg.mpm_spacing_m} m"
            t_part += time.perf_counter() - t
            deform.append(
                DeformableObject(
                    name=name,
                    solver=phys.solver,
                    particles_m=tuple(map(tuple, X)),
                    radius_m=radius,
                    material=phys.material,
                    rgba=(*rgb, 1.0),
                )
            )
            ext = X.max(0) - X.min(0)
            diags.append(
                ObjectDiagnostics(
                    name,
                    q.name,
                    q.kind,
                    q.role,
                    deform[-1].material.model,
                    len(pts),
                    int(seg.mask.sum()),
                    seg.score,
                    size_m=geo.vec3(ext, 4),
                    position_m=geo.vec3(X.mean(0), 4),
                    n_particles=len(X),
                    sources=phys.sources,
                    note=note,
                )
            )
    timings.update(reconstruction=t_rec, particles=t_part, physics=t_phys)
    (bx0, bx1), (by0, by1) = ts.table_xy_bounds_m
    table = Table(
        size_xy_m=(max(bx1 - bx0, 0.3) + 0.1, max(by1 - by0, 0.3) + 0.1), center_xy_m=((bx0 + bx1) / 2, (by0 + by1) / 2)
    )
    g = observation.gripper
    scene = SceneSpec(
        table=table,
        objects=tuple(rigid),
        deformables=tuple(deform),
        gripper=GripperSpec(start=g.pose, start_width_m=min(g.width_m, GRIPPER_MAX_WIDTH_M), tool=g.tool),
        cameras=(observation.camera,),
        workspace=observation.workspace,
    )
    if meshes:
        scene = scene.model_copy(update={"base_dir": str(cache_meshes(meshes, parts))})
    timings["total"] = time.perf_counter() - t0
    if q1_source not in ("offline", "given"):
        warnings.append(f"Q1 source: {q1_source}")
    return PerceivedScene(
        scene,
        tuple(diags),
        tuple(clamps),
        timings,
        geo.vec3(plane.normal),
        dz,
        tuple(warnings),
        queries,
        masks,
        meshes,
        parts,
        fits,
        free_ends,
        observation.rgb,
        frame,
        observation,
        hidden_ends,
    )


def mesh_cache_root() -> Path:
    """Where perceived meshes are cached: ``$SIMPACT_CACHE/meshes`` (default ``~/.cache/simpact/meshes``)."""
    import os

    return Path(os.environ.get("SIMPACT_CACHE", Path.home() / ".cache" / "simpact")) / "meshes"


def cache_meshes(meshes: dict[str, Any], parts: dict[str, tuple]) -> Path:
    """Write ``meshes/<name>.obj`` and ``meshes/<name>_part<i>.obj`` under a folder named by their content hash
    and return that folder: a scene with ``base_dir`` set to it resolves its mesh files without a scene dir."""
    import hashlib

    blobs = {}
    for name, mesh in meshes.items():
        blobs[f"{name}.obj"] = mesh.export(file_type="obj").encode()
        for i, part in enumerate(parts.get(name, ())):
            blobs[f"{name}_part{i}.obj"] = part.export(file_type="obj").encode()
    h = hashlib.sha256()
    for k in sorted(blobs):
        h.update(k.encode() + b"\0" + blobs[k])
    root = mesh_cache_root() / h.hexdigest()[:16]
    if not (root / ".complete").exists():
        (root / "meshes").mkdir(parents=True, exist_ok=True)
        for k, b in blobs.items():
            (root / "meshes" / k).write_bytes(b)
        (root / ".complete").touch()  # written last: a folder without it is rewritten
    return root


# --- output -------------------------------------------------------------------------------------------------
_PALETTE = [(255, 64, 64), (64, 160, 255), (80, 220, 80), (255, 200, 40), (200, 80, 255), (40, 220, 220)]


def render_overlay(perceived: PerceivedScene) -> np.ndarray:
    """Masks, fitted boxes / particles and pose axes drawn over the RGB, as an (H, W, 3) uint8 image."""
    from PIL import Image, ImageDraw

    if perceived.rgb is None:
        raise ValueError("the perceived scene keeps no image to draw on")
    rgb = perceived.rgb.astype(float)
    cam = perceived.scene.cameras[0]
    T_cam_world = geo.invert_transform(cam.T)
    K = cam.intrinsics
    dz = np.array([0.0, 0.0, perceived.table_offset_m])  # scene (table at 0) -> observation world

    def proj(P):
        Pc = geo.transform_points(T_cam_world, np.asarray(P) + dz)
        return [tuple(p) for p in K.project(Pc)]

    names = list(perceived.masks)
    for i, n in enumerate(names):
        m = perceived.masks[n]
        rgb[m] = 0.55 * rgb[m] + 0.45 * np.array(_PALETTE[i % len(_PALETTE)])
    img = Image.fromarray(rgb.clip(0, 255).astype(np.uint8))
    dr = ImageDraw.Draw(img)
    edges = [(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]
    colour = {n: _PALETTE[i % len(_PALETTE)] for i, n in enumerate(names)}
    for o in perceived.scene.objects:
        T = o.pose.as_matrix()
        s = np.array(o.size_m) / 2
        corners = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)]) * s
        uv = proj(geo.transform_points(T, corners))
        for a, b in edges:
            dr.line([uv[a], uv[b]], fill=colour.get(o.name, (255, 255, 255)), width=2)
        L = 0.5 * float(max(o.size_m))
        axes = proj(geo.transform_points(T, np.array([[0, 0, 0], [L, 0, 0], [0, L, 0], [0, 0, L]])))
        for k, c in enumerate([(255, 0, 0), (0, 255, 0), (0, 0, 255)]):
            dr.line([axes[0], axes[k + 1]], fill=c, width=2)
        dr.text((uv[7][0] + 3, uv[7][1] - 12), f"{o.name} {o.shape}", fill=(255, 255, 255))
    for d in perceived.scene.deformables:
        X = d.points
        X = X[:: max(1, len(X) // 400)]
        for u, v in proj(X):
            dr.point((u, v), fill=colour.get(d.name, (255, 255, 0)))
        if d.name in perceived.rope_free_end:
            u, v = proj(np.array([perceived.rope_free_end[d.name]]))[0]
            dr.ellipse([u - 5, v - 5, u + 5, v + 5], outline=(255, 255, 0), width=2)
            dr.text((u + 6, v - 6), "free end", fill=(255, 255, 0))
        u, v = proj(X.mean(0, keepdims=True))[0]
        dr.text((u, v), f"{d.name} {d.material.model}", fill=(255, 255, 255))
    return np.asarray(img)


def write_scene_dir(perceived: PerceivedScene, out_dir: str | Path) -> Path:
    """scene.json (loadable by the simulators), meshes/*.obj, overlay.png and perception.json."""
    from PIL import Image

    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    if perceived.meshes:
        import shutil

        (d / "meshes").mkdir(exist_ok=True)
        src = (
            Path(perceived.scene.base_dir)
            if perceived.scene.base_dir
            else cache_meshes(perceived.meshes, perceived.parts)
        )
        for o in perceived.scene.objects:
            for rel in (o.mesh_file, *o.convex_parts):
                if rel is not None:
                    shutil.copyfile(src / rel, d / rel)
    perceived.scene.save(d / "scene.json")
    if perceived.rgb is not None:
        Image.fromarray(render_overlay(perceived)).save(d / "overlay.png")
    (d / "perception.json").write_text(json.dumps(perceived.summary(), indent=1))
    return d
