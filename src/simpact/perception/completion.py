"""Shapes that are not primitives: choosing between the primitive fit and a completed mesh, and a box seen as one
face.

:func:`complete_shape` takes the primitive reconstruction of one object (``reconstruct.PrimitiveReconstructor``)
and its visible points and returns either that fit unchanged or a better one:

- a box seen as a single vertical face (a footprint as thin as the depth noise, facing the camera) is extruded away
  from the camera to a plausible depth: a cube's edge, else the smaller of the two extents seen;
- a hinted primitive (box, cylinder, sphere) that *fits* is kept as it is: at most 10 % of the points lie over
  5 mm (or three depth-noise sigmas) from its surface, and the camera saw past at most 15 % of its surface facing
  it (the depth image shows something farther there: the primitive fills space seen empty). A box hint also stands
  when a box in any orientation fits (a box leaning on another is still a box);
- only a hinted primitive that does not fit, or no hint (or "mesh"), is compared with the alternatives: the other
  primitives and the completed meshes (``solids``), each scored by the trimmed mean distance of the points to its
  surface, plus 2 cm times its seen-past fraction, plus a penalty for its complexity (none for the VLM's hint: a
  prior, not a verdict).

A round object (Q1's hint cylinder, bowl or sphere, or a round noun: can, bottle, jar, cup, ...) is also completed
by revolving its profile about a fitted vertical axis; any object by a height map extruded to its support and
mirrored, where hidden, about the vertical plane through its centre facing the camera. Bowls and open containers
keep their fits (their parts are built for things to sit in them). The mass stays Q2's answer; the simulator spreads
it over the convex pieces by their volumes, so it sits where the completed shape has material.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import partial

import numpy as np
from pydantic import Field

from simpact.core import geometry as geo
from simpact.core.observation import Observation
from simpact.core.types import Frozen
from simpact.perception.reconstruct import RigidFit, fit_upright_circle
from simpact.perception.segment import Plane
from simpact.perception.solids import (
    DepthView,
    convex_pieces,
    free_space_violation,
    mirrored_heightfield_mesh,
    revolved_mesh,
    surface_distances_m,
)

ROUND_NOUNS = re.compile(
    r"\b(can|tin|bottle|jar|cup|mug|glass|tumbler|vase|pot|bowl|puck|disc|disk|cylinder|tube|candle|ball|sphere)s?\b",
    re.IGNORECASE,
)
CUBE_NOUNS = re.compile(r"\b(cube|dice|die)s?\b", re.IGNORECASE)
ROUND_HINTS = ("cylinder", "bowl", "sphere")


class CompletionConfig(Frozen):
    """When and how a primitive fit gives way to a completed shape (see the module docstring)."""

    enabled: bool = True
    # A hinted primitive is kept as fitted unless more than ``max_far_fraction`` of the points lie farther than
    # ``far_m`` (or 3 times the table's depth noise) from its surface, or the camera looks past more than
    # ``max_free_space`` of its surface facing it (it fills space that was seen empty).
    far_m: float = Field(0.005, gt=0)
    max_far_fraction: float = Field(0.1, ge=0, le=1)
    max_free_space: float = Field(0.15, ge=0, le=1)
    # A candidate's score: the trimmed mean distance of the points to its surface, plus ``free_space_weight_m``
    # times its free-space fraction, plus a complexity penalty: none for the hinted primitive, then another
    # primitive, a revolved mesh, a mirrored height-map mesh (built from the very points it is scored on).
    free_space_weight_m: float = Field(0.02, ge=0)
    other_primitive_penalty_m: float = Field(0.0005, ge=0)
    revolved_penalty_m: float = Field(0.001, ge=0)
    mirrored_penalty_m: float = Field(0.0015, ge=0)
    cell_m: float = Field(0.003, gt=0)  # height-map cells and profile rings
    trim: float = Field(0.98, gt=0, le=1)  # the closest fraction of the points a residual averages (mask edges)
    # A box's footprint thinner than this, its thin side towards the camera, is a single face seen.
    single_face_max_depth_m: float = Field(0.006, gt=0)
    coacd_threshold: float = Field(0.05, gt=0)
    max_convex_pieces: int = Field(16, ge=1)


def is_round(name: str, shape_hint: str | None) -> bool:
    """Rotationally symmetric about the vertical, by Q1's shape hint or by the object's noun."""
    return shape_hint in ROUND_HINTS or ROUND_NOUNS.search(name) is not None


def primitive_distances_m(shape: str, size_m: np.ndarray, T_world_obj: np.ndarray, points_world: np.ndarray):
    """Distance (N,) of each point to the surface of a box, upright cylinder or sphere (RigidObject's size)."""
    Q = geo.transform_points(geo.invert_transform(T_world_obj), np.asarray(points_world, float))
    s = np.asarray(size_m, float)
    if shape == "box":
        q = np.abs(Q) - s / 2
    elif shape == "cylinder":
        q = np.column_stack([np.linalg.norm(Q[:, :2], axis=1) - s[0] / 2, np.abs(Q[:, 2]) - s[2] / 2])
    elif shape == "sphere":
        return np.abs(np.linalg.norm(Q, axis=1) - s[0] / 2)
    else:
        raise ValueError(f"no analytic surface for shape {shape!r}; valid: box, cylinder, sphere")
    # |signed distance| of the solid: outside, the distance to the nearest face; inside, to the nearest face too.
    return np.abs(np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(1), 0.0))


def single_face_box(
    fit: RigidFit, points_world: np.ndarray, view: DepthView, noise_m: float, name: str, cfg: CompletionConfig
) -> RigidFit | None:
    """The box extruded away from the camera when ``fit`` is a box seen as one vertical face, else None.

    A face: a footprint no deeper than ``single_face_max_depth_m`` (or 4 times the depth noise ``noise_m``) and a
    quarter of its other extents, its thin side within 50 degrees of the view. The extruded box must not fill space
    the camera saw past (a thin plate whose top shows stays a plate).
    """
    box = fit.box
    s = np.asarray(box.size_m, float)
    thin = int(np.argmin(s[:2]))
    seen = np.delete(s, thin)  # the face's width and height
    if s[thin] > max(cfg.single_face_max_depth_m, 4 * noise_m) or s[thin] > 0.25 * seen.min():
        return None
    R = geo.rpy_to_matrix(0.0, 0.0, box.yaw_rad)
    axis = R[:, thin]
    into = box.centre_m - view.T_world_cam[:3, 3]
    into[2] = 0.0
    into /= max(float(np.linalg.norm(into)), 1e-9)
    if abs(float(axis @ into)) < np.cos(np.radians(50)):  # an edge-on sliver, not a face towards the camera
        return None
    away = axis * np.sign(axis @ into)
    cube = CUBE_NOUNS.search(name) is not None
    # Mask edges lose a pixel or two: the larger visible extent is the nearer to a cube's edge.
    depth = float(seen.max() if cube else seen.min())
    face = float(np.median(np.asarray(points_world, float) @ away))  # the face's plane along ``away``
    centre = box.centre_m + away * (face + depth / 2 - float(box.centre_m @ away))
    size = s.copy()
    size[thin] = depth
    T = geo.make_transform(R, centre)
    if free_space_violation(primitive_mesh("box", size, T), view) > cfg.max_free_space:
        return None
    why = "a cube's edge" if cube else "the smaller extent seen"
    note = f"one face seen ({s[thin] * 1000:.1f} mm deep): extruded {depth * 100:.1f} cm away from the camera ({why})"
    return replace(fit, shape="box", size_m=size, T_world_obj=T, icp_rmse_m=float("nan"), note=note)


def oriented_box(points_world: np.ndarray, trim_pct: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """(size (3,), T_world_box (4, 4)) of a box in any orientation around the points (N, 3): the axes of their
    minimum-volume bounding box, the extents between the ``trim_pct`` and ``100 - trim_pct`` percentiles along them
    (the bounding box itself reaches out to the depth noise's extremes)."""
    import trimesh

    to_box, _ = trimesh.bounds.oriented_bounds(np.asarray(points_world, float))
    L = geo.transform_points(to_box, np.asarray(points_world, float))
    lo, hi = np.percentile(L, trim_pct, axis=0), np.percentile(L, 100 - trim_pct, axis=0)
    return hi - lo, geo.invert_transform(to_box) @ geo.make_transform(np.eye(3), (lo + hi) / 2)


def primitive_mesh(shape: str, size_m: np.ndarray, T_world_obj: np.ndarray):
    """A box, upright cylinder or sphere of RigidObject's ``size_m`` at ``T_world_obj``, as a trimesh."""
    import trimesh

    s = np.asarray(size_m, float)
    if shape == "box":
        return trimesh.creation.box(extents=s, transform=T_world_obj)
    if shape == "cylinder":
        return trimesh.creation.cylinder(radius=s[0] / 2, height=s[2], sections=48, transform=T_world_obj)
    m = trimesh.creation.icosphere(subdivisions=3, radius=s[0] / 2)
    m.apply_transform(T_world_obj)
    return m


@dataclass(frozen=True)
class Candidate:
    """One shape for the points: how well it fits them, and how to build its RigidFit."""

    what: str
    residual_m: float  # trimmed mean distance of the points to its surface
    far_fraction: float  # of the points farther than the far distance from its surface
    free_space: float  # of its surface facing the camera where the camera saw past it
    penalty_m: float
    build: Callable[[], RigidFit]

    def score_m(self, cfg: CompletionConfig) -> float:
        return self.residual_m + cfg.free_space_weight_m * self.free_space + self.penalty_m


def _mesh_fit(fit: RigidFit, mesh_world, yaw_rad: float, note: str, cfg: CompletionConfig) -> RigidFit:
    """A RigidFit of shape "mesh" whose frame sits at the mesh's bounding-box centre, turned by ``yaw_rad``."""
    R = geo.rpy_to_matrix(0.0, 0.0, yaw_rad)
    V = np.asarray(mesh_world.vertices) @ R  # world -> yawed axes (row vectors)
    lo, hi = V.min(0), V.max(0)
    T = geo.make_transform(R, R @ ((lo + hi) / 2))
    mesh = mesh_world.copy()
    mesh.apply_transform(geo.invert_transform(T))
    pieces, how = convex_pieces(mesh, cfg.coacd_threshold, cfg.max_convex_pieces)
    vol_cm3 = abs(float(mesh.volume)) * 1e6
    return RigidFit(
        "mesh",
        hi - lo,
        T,
        fit.box,
        float("nan"),
        mesh=mesh,
        convex_parts=pieces,
        note=f"{note}; volume {vol_cm3:.0f} cm^3, {how}",
    )


class _Scorer:
    """Scores candidate surfaces against one object's points and the depth image they came from."""

    def __init__(self, P: np.ndarray, observation: Observation, plane: Plane, cfg: CompletionConfig):
        self.P, self.cfg = P, cfg
        self.far_m = max(cfg.far_m, 3 * plane.residual_m)  # depth noise on the table, from the plane fit
        self.view = DepthView(observation.camera, observation.depth_m, self.far_m)

    def candidate(self, what: str, mesh_world, d: np.ndarray, penalty_m: float, build) -> Candidate:
        d = np.sort(np.abs(d))
        residual = float(d[: max(int(np.ceil(self.cfg.trim * len(d))), 1)].mean())
        free = free_space_violation(mesh_world, self.view)
        return Candidate(what, residual, float(np.mean(d > self.far_m)), free, penalty_m, build)

    def primitive(self, shape: str, size_m, T, penalty_m: float, build) -> Candidate:
        d = primitive_distances_m(shape, size_m, T, self.P)
        return self.candidate(shape, primitive_mesh(shape, size_m, T), d, penalty_m, build)

    def fits(self, c: Candidate) -> bool:
        """Near enough to the points and clear of the space the camera saw past to stand as the object."""
        return c.far_fraction <= self.cfg.max_far_fraction and c.free_space <= self.cfg.max_free_space

    def mesh(self, what: str, mesh_world, penalty_m: float, build) -> Candidate:
        return self.candidate(what, mesh_world, surface_distances_m(mesh_world, self.P), penalty_m, build)


def complete_shape(
    fit: RigidFit,
    points_world: np.ndarray,
    name: str,
    shape_hint: str | None,
    plane: Plane,
    observation: Observation,
    cfg: CompletionConfig | None = None,
) -> RigidFit:
    """The primitive ``fit`` of one object, or the better completed shape (see the module docstring).

    ``points_world`` (N, 3) are the object's points in the observation's frame, ``plane`` its support.
    """
    cfg = cfg or CompletionConfig()
    hint = shape_hint or "mesh"
    if not cfg.enabled or hint in ("bowl", "open_box") or fit.container is not None or len(points_world) < 30:
        return fit
    P = np.asarray(points_world, float)
    score = _Scorer(P, observation, plane, cfg)
    if hint == "box":
        extruded = single_face_box(fit, P, score.view, plane.residual_m, name, cfg)
        if extruded is not None:
            return extruded
    candidates: list[Candidate] = []
    if hint in ("box", "cylinder", "sphere"):
        hinted = score.primitive(hint, fit.size_m, fit.T_world_obj, 0.0, lambda: fit)
        if score.fits(hinted):
            return fit
        if hint == "box" and score.fits(score.primitive("box", *oriented_box(P), 0.0, lambda: fit)):
            return fit  # a box after all, only tilted (leaning on another): the shape hint was right
        candidates.append(replace(hinted, what=f"{hint} (hinted)"))
    z0 = float(np.median(plane.z_at(P[:, :2])))
    box = fit.box
    for shape in ("box", "cylinder"):
        if shape == hint:
            continue
        if shape == "box":
            size, T = np.asarray(box.size_m, float), box.T_world_obj
        else:
            c, r = fit_upright_circle(P, z0, (0.1, 0.75))
            size = np.array([2 * r, 2 * r, box.size_m[2]])
            T = geo.make_transform(np.eye(3), np.array([c[0], c[1], z0 + box.size_m[2] / 2]))
        prim = RigidFit(shape, size, T, box, float("nan"), note=f"{shape} by fit")
        candidates.append(score.primitive(shape, size, T, cfg.other_primitive_penalty_m, lambda f=prim: f))
    if is_round(name, shape_hint):
        rev, _ = revolved_mesh(P, z0, cfg.cell_m)
        how = "revolved about a fitted vertical axis"
        build = partial(_mesh_fit, fit, rev, box.yaw_rad, how, cfg)
        candidates.append(score.mesh("revolved", rev, cfg.revolved_penalty_m, build))
    T_sup = box.T_world_obj @ geo.make_transform(np.eye(3), np.array([0.0, 0.0, z0 - box.centre_m[2]]))
    P_sup = geo.transform_points(geo.invert_transform(T_sup), P)  # the box's axes, z = 0 on the support
    floor = max(float(np.percentile(P_sup[:, 2], 1)), cfg.cell_m)
    hf = mirrored_heightfield_mesh(P_sup, score.view, T_sup, cfg.cell_m, floor)
    hf.apply_transform(T_sup)
    how = "extruded to the support, mirrored where hidden"
    build = partial(_mesh_fit, fit, hf, box.yaw_rad, how, cfg)
    candidates.append(score.mesh("mirrored", hf, cfg.mirrored_penalty_m, build))
    candidates.sort(key=lambda c: c.score_m(cfg))
    best = candidates[0].build()
    table = "; ".join(
        f"{c.what} {c.score_m(cfg) * 1000:.1f} ({c.residual_m * 1000:.1f} mm off, {c.free_space:.0%} seen through)"
        for c in candidates
    )
    return replace(best, note=f"{best.note} (scores, mm: {table})")
