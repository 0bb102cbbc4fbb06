"""``perceive(observation) -> PerceivedScene``: the paper's CreateSim on the CPU, and the scene directory writer.

Steps: Q1 (which objects, rigid or deformable), segmentation, table plane, per rigid object a shape and pose
(``reconstruct``) and Q2; per deformable Q3 then Q4/Q5 and particles (``particles``). The scene's table top is
z = 0: if the fitted plane lies elsewhere (a calibration offset) the objects are re-referenced to it and the
offset is reported in ``warnings``. Each rigid object stands on its local support (a bin's floor, a raised part
of the table; ``segment.mask_support``), and a support no query names joins the scene ("support of <object>").
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from pydantic import ValidationError

from simpact.core import geometry as geo
from simpact.core.frames import TableFrame
from simpact.core.observation import Observation
from simpact.core.scene import DeformableObject, GripperSpec, RigidObject, SceneSpec, Table
from simpact.core.types import GRIPPER_MAX_WIDTH_M, Pose
from simpact.errors import PerceptionError, VLMError
from simpact.perception.completion import complete_shape
from simpact.perception.frame import check_frame, estimate_table_frame
from simpact.perception.grounding import Grounder
from simpact.perception.holders import _extend_under_holder, _support_owner, rope_end_supports, surface_supports
from simpact.perception.objects import ObjectQuery, ObjectsAnswer
from simpact.perception.occlusion import hidden_run
from simpact.perception.particles import fill_to_table, rope_centreline
from simpact.perception.physics import Clamp, fallback_answer, physical_parameters_many
from simpact.perception.points import container_points, object_points
from simpact.perception.reconstruct import PrimitiveReconstructor, Reconstructor, RigidFit
from simpact.perception.remembered import (
    KnownObject,
    fit_known_footprint,
    grow_to_known,
    split_merged,
    stacked_supports,
)
from simpact.perception.result import MIN_SEGMENT_PX, ObjectDiagnostics, PerceivedScene, PerceptionConfig
from simpact.perception.scene_dir import cache_meshes, render_overlay, write_scene_dir  # noqa: F401 - re-exported
from simpact.perception.segment import Plane, Segment, Segmenter, TabletopSegmenter, mask_support
from simpact.perception.segment.held import held_base
from simpact.vlm.protocol import VLMBackend, VLMRequest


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


def perceive(
    observation: Observation,
    vlm: VLMBackend | None = None,
    config: PerceptionConfig | None = None,
    segmenter: Segmenter | None = None,
    reconstructor: Reconstructor | None = None,
    frame: TableFrame | None = None,
    queries: Sequence[ObjectQuery] | None = None,
    known: Mapping[str, KnownObject] | None = None,
) -> PerceivedScene:
    """Build the simulation scene from one observation (see the module docstring).

    The scene is in the planning (table) frame: ``frame`` (measured from the depth when not given; the planner
    passes the identity for an observation it has already moved into that frame). ``PerceivedScene.frame`` and
    ``observation`` say which frame and how the observation looked in it. ``queries`` gives Q1's answer (the
    task objects) directly; without it Q1 asks ``vlm`` (or the offline stand-in). ``known`` gives the rigid objects
    as perceived before an action, by scene name: objects stacked since are told apart with their sizes
    (``remembered``)."""
    cfg = config or PerceptionConfig()
    timings: dict[str, float] = {}
    warnings: list[str] = []
    frame = frame if frame is not None else estimate_table_frame(observation, vlm=vlm)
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
    grounder = None if cfg.grounding == "never" else Grounder(vlm, cfg.segmenter, always=cfg.grounding == "always")
    tabletop = TabletopSegmenter(cfg.segmenter, locate=grounder)
    segs = (segmenter or tabletop).segment(observation, queries)
    grounded: dict[str, str] = {}
    if grounder is not None and grounder.asked is not None:
        grounded = {n: grounder.source for n in grounder.asked.context["objects"]}
        if grounder.source.startswith("offline-fallback"):
            warnings.append(f"locate: {grounder.source}; the offline stand-in located {sorted(grounded)}")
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

    known = known or {}
    segs = split_merged(observation, plane, queries, segs, known, cfg.segmenter)
    stacked = stacked_supports(observation, plane, queries, segs, known, cfg.segmenter, ts.robot_pixels)
    extra_q, extra_s = rope_end_supports(observation, queries, segs, ts)
    queries, segs = queries + extra_q, tuple(segs) + extra_s
    extra_q, extra_s = surface_supports(observation, queries, segs, ts, cfg.segmenter, settled=set(stacked))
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
    held = {  # an object hanging from the jaws rests on nothing: it is fitted from its own lowest point
        name: base
        for q, seg, name in items
        if q.kind == "rigid"
        and (base := held_base(observation, plane, seg.mask, supports[name][0], cfg.segmenter.above_table_m))
        is not None
    }
    supports.update({name: (base, np.zeros(0, np.int64)) for name, base in held.items()})
    supports.update({name: stacked[q.name][:2] for q, _, name in items if q.name in stacked and not q.plural})
    # what a stacked object rests on hides its top: its remembered footprint resolves its sides
    beneath = {
        name for q, _, name in items if not q.plural and name in known and q.name in {r.on for r in stacked.values()}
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
            if name in beneath:
                fit = fit_known_footprint(fit, pts, known[name])
            if name in beneath or name in held:  # partly hidden: under the upper, by the fingers
                if name in known:
                    fit = grow_to_known(fit, known[name], cam_pos)
            elif reconstructor is None:  # in full view; a plug-in reconstructor completes its own shapes
                fit = complete_shape(fit, pts, q.name, q.shape, on, observation, cfg.completion)
            t_rec += time.perf_counter() - t
            support = (
                "gripper" if name in held else "table" if sup_h == 0.0 else _support_owner(sup_pix, masks_all, name)
            )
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
            container = fit.container.spec() if fit.container is not None else None
            shape = fit.shape
            if container is not None and (
                2 * container.wall_thickness_m >= min(fit.size_m[:2]) or container.floor_height_m >= fit.size_m[2]
            ):  # a degenerate fit (walls or floor at least the box itself): no container to speak of
                warnings.append(f"'{q.name}' looked like a container too small for its own walls: fitted as a box")
                container, shape = None, "box"
            rigid.append(
                RigidObject(
                    name=name,
                    shape=shape,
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
                    container=container,
                )
            )
            diags.append(
                ObjectDiagnostics(
                    name,
                    q.name,
                    q.kind,
                    q.role,
                    shape,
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
        grounded,
    )
