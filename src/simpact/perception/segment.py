"""Segmentation: ``Segmenter.segment(observation, queries) -> tuple[Segment, ...]``.

The offline default, :class:`TabletopSegmenter`, needs no model: the table plane by RANSAC, the points above it
voxelized and linked into clusters only between neighbours of similar colour (so touching objects of different
colours separate), then each query ("pink bowl") assigned to one cluster by colour words (standard CSS named
colours, several shades per word, the nearest in Lab with lightness down-weighted) and shape cues (Hungarian
assignment). A plural group query ("the other cartons") then takes every unclaimed cluster of the same shape and
size class as its ``similar_to`` object's cluster, one segment per member. Clusters no query claims are
distractors and are left out.

Two details matter after the robot has acted. The robot's own gripper (palm, jaws and the wrist column above
them, at the observation's proprioceptive pose) is filtered out before clustering, as a robot self-filter
does. And components too small to be an object, of one colour and within 15 cm of each other, together form
one *scattered* cluster (beans strewn over a box floor), which only a deformable query can take; pieces of
the table's colour are depth noise. A query
that names a colour never takes a cluster of a very different colour, so an object that is not visible is
reported missing instead of being matched to the wrong thing. Known limit: a single flat bean (5.6 mm) lying
on the table is below the 6 mm above-table threshold that keeps the depth noise out, so strays are invisible.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np
from pydantic import BaseModel, ConfigDict, Field
from scipy.optimize import linear_sum_assignment
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import ConvexHull, cKDTree

from simpact.core import geometry as geo
from simpact.core.observation import Observation
from simpact.core.types import GripperState
from simpact.errors import ConfigError, PerceptionError
from simpact.perception.objects import ObjectQuery


@dataclass(frozen=True, eq=False)
class Segment:
    name: str  # the query's name
    mask: np.ndarray  # (H, W) bool
    score: float  # 0..1, higher is a better match
    member: int | None = None  # for a plural group query: which member (0, 1, ...), else None


@runtime_checkable
class Segmenter(Protocol):
    def segment(self, observation: Observation, queries: Sequence[ObjectQuery]) -> tuple[Segment, ...]:
        """One segment per query found (one per member for a plural query); a query with no match is left out."""
        ...


# --- table plane ------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Plane:
    """The plane n . x = d in the world frame (unit normal pointing up, towards the camera side)."""

    normal: np.ndarray  # (3,)
    offset_m: float
    inlier_fraction: float

    def height(self, points: np.ndarray) -> np.ndarray:
        """Signed distance of points (..., 3) above the plane, metres."""
        return points @ self.normal - self.offset_m

    @property
    def tilt_deg(self) -> float:
        return float(np.degrees(np.arccos(np.clip(abs(self.normal[2]), -1, 1))))

    def z_at(self, xy: np.ndarray) -> np.ndarray:
        n = self.normal
        return (self.offset_m - xy[..., 0] * n[0] - xy[..., 1] * n[1]) / n[2]


_Z_UP = np.array([0.0, 0.0, 1.0])


def _svd_plane(P: np.ndarray, up: np.ndarray = _Z_UP) -> tuple[np.ndarray, float]:
    c = P.mean(0)
    Q = P - c
    n = np.linalg.eigh(Q.T @ Q)[1][:, 0]  # smallest-eigenvalue direction: the SVD's last row, 50x cheaper
    if n @ up < 0:
        n = -n
    return n, float(n @ c)


def fit_table_plane(points_world: np.ndarray, threshold_m: float = 0.005, iterations: int = 200,
                    subset: int = 5000, max_tilt_deg: float = 30.0, seed: int = 0,
                    up: np.ndarray = _Z_UP) -> tuple[Plane, np.ndarray]:
    """RANSAC for the dominant plane among points (N, 3) whose normal is within ``max_tilt_deg`` of ``up`` (the
    world's z by default; the world's up expressed in the points' own frame otherwise, e.g. a camera's).

    Hypotheses are scored on a random subset of ``subset`` points (scoring all 250k costs seconds), the best is
    refit by SVD on all its inliers (twice). Returns the plane and the inlier mask (N,).
    """
    P = np.asarray(points_world, float)
    if len(P) < 3:
        raise PerceptionError("too few valid depth points to find the table plane: check the depth image")
    rng = np.random.default_rng(seed)
    S = P[rng.choice(len(P), size=min(subset, len(P)), replace=False)]
    tri = S[rng.integers(0, len(S), size=(iterations, 3))]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(n, axis=1)
    ok = norm > 1e-9
    n[ok] /= norm[ok, None]
    up = np.asarray(up, float)
    n[n @ up < 0] *= -1
    ok &= n @ up > np.cos(np.radians(max_tilt_deg))  # the table is near-horizontal in the world frame
    if not ok.any():
        raise PerceptionError("no horizontal plane found in the depth: check T_world_cam (is z up?)")
    n, tri = n[ok], tri[ok]
    d = np.einsum("ij,ij->i", n, tri[:, 0])
    score = (np.abs(S @ n.T - d) < threshold_m).sum(0)
    best = int(np.argmax(score))
    normal, off = n[best], float(d[best])
    for _ in range(2):
        inl = np.abs(P @ normal - off) < threshold_m
        normal, off = _svd_plane(P[inl], up)
    inl = np.abs(P @ normal - off) < threshold_m
    return Plane(normal=normal, offset_m=off, inlier_fraction=float(inl.mean())), inl


# --- colour --------------------------------------------------------------------------------------------------
def rgb_to_lab(rgb: np.ndarray) -> np.ndarray:
    """sRGB (..., 3) in 0..255 or 0..1 floats to CIE Lab (D65)."""
    c = np.asarray(rgb, float)
    if c.max(initial=0) > 1.0:
        c = c / 255.0
    c = np.where(c > 0.04045, ((c + 0.055) / 1.055) ** 2.4, c / 12.92)
    M = np.array([[0.4124, 0.3576, 0.1805], [0.2126, 0.7152, 0.0722], [0.0193, 0.1192, 0.9505]])
    xyz = c @ M.T / np.array([0.9505, 1.0, 1.089])
    f = np.where(xyz > 0.008856, np.cbrt(xyz), 7.787 * xyz + 16 / 116)
    return np.stack([116 * f[..., 1] - 16, 500 * (f[..., 0] - f[..., 1]), 200 * (f[..., 1] - f[..., 2])], -1)


# Standard named colours, sRGB 0..255 as published: the CSS Color Module Level 4 named colours (W3C, section 6.1,
# https://www.w3.org/TR/css-color-4/#named-colors; the X11 names as the web fixed them), and one entry of the xkcd
# colour survey (https://xkcd.com/color/rgb.txt, CC0), since CSS names no dark brown.
STANDARD_COLOURS: dict[str, tuple[int, int, int]] = {
    "white": (255, 255, 255), "whitesmoke": (245, 245, 245), "ghostwhite": (248, 248, 255), "snow": (255, 250, 250),
    "ivory": (255, 255, 240), "black": (0, 0, 0), "gray": (128, 128, 128), "dimgray": (105, 105, 105),
    "darkgray": (169, 169, 169), "silver": (192, 192, 192), "red": (255, 0, 0), "darkred": (139, 0, 0),
    "firebrick": (178, 34, 34), "crimson": (220, 20, 60), "hotpink": (255, 105, 180), "deeppink": (255, 20, 147),
    "palevioletred": (219, 112, 147), "orange": (255, 165, 0), "darkorange": (255, 140, 0), "coral": (255, 127, 80),
    "yellow": (255, 255, 0), "gold": (255, 215, 0), "green": (0, 128, 0), "darkgreen": (0, 100, 0),
    "forestgreen": (34, 139, 34), "seagreen": (46, 139, 87), "mediumseagreen": (60, 179, 113),
    "limegreen": (50, 205, 50), "blue": (0, 0, 255), "mediumblue": (0, 0, 205), "royalblue": (65, 105, 225),
    "dodgerblue": (30, 144, 255), "cornflowerblue": (100, 149, 237), "steelblue": (70, 130, 180),
    "purple": (128, 0, 128), "rebeccapurple": (102, 51, 153), "mediumpurple": (147, 112, 219),
    "darkmagenta": (139, 0, 139), "violet": (238, 130, 238), "darkviolet": (148, 0, 211),
    "blueviolet": (138, 43, 226), "brown": (165, 42, 42), "saddlebrown": (139, 69, 19), "sienna": (160, 82, 45),
    "chocolate": (210, 105, 30), "peru": (205, 133, 63), "beige": (245, 245, 220), "tan": (210, 180, 140),
    "wheat": (245, 222, 179), "cyan": (0, 255, 255), "darkcyan": (0, 139, 139), "darkturquoise": (0, 206, 209),
    "xkcd:dark brown": (52, 28, 2),
}
# The colour words of object names ("pink bowl"), each with the standard shades a person calls by that word: its
# own keyword and its darker or deeper variants, so that a shaded surface finds one near it. The chromatic words
# leave out the pale tints (L* over 70 with CIE chroma under 30, as CSS "pink" itself, L* 84 and chroma 24): a
# grey surface in light reaches them.
# A material with a typical colour counts as a word too ("coffee": roasted beans are dark brown).
COLOUR_WORDS: dict[str, tuple[str, ...]] = {
    "white": ("white", "whitesmoke", "ghostwhite", "snow", "ivory"), "black": ("black",),
    "grey": ("gray", "dimgray", "darkgray", "silver"), "gray": ("gray", "dimgray", "darkgray", "silver"),
    "red": ("red", "darkred", "firebrick", "crimson"), "pink": ("hotpink", "deeppink", "palevioletred"),
    "orange": ("orange", "darkorange", "coral"), "yellow": ("yellow", "gold"),
    "green": ("green", "darkgreen", "forestgreen", "seagreen", "mediumseagreen", "limegreen"),
    "blue": ("blue", "mediumblue", "royalblue", "dodgerblue", "cornflowerblue", "steelblue"),
    "purple": ("purple", "rebeccapurple", "mediumpurple", "darkmagenta"),
    "violet": ("violet", "darkviolet", "blueviolet"),
    "brown": ("brown", "saddlebrown", "sienna", "chocolate", "peru"), "beige": ("beige", "tan", "wheat"),
    "cyan": ("cyan", "darkcyan", "darkturquoise"), "coffee": ("saddlebrown", "xkcd:dark brown"),
}
# Down-weight lightness: shading changes L much more than hue.
_LAB_WEIGHTS = np.array([0.35, 1.0, 1.0])


def colour_distance(lab_a: np.ndarray, lab_b: np.ndarray) -> np.ndarray:
    return np.linalg.norm((np.asarray(lab_a) - np.asarray(lab_b)) * _LAB_WEIGHTS, axis=-1)


def name_colour(name: str) -> np.ndarray | None:
    """Lab shades (S, 3) of the first colour word in an object name ("pink bowl"), or None."""
    for w in name.lower().replace("-", " ").split():
        if w in COLOUR_WORDS:
            return rgb_to_lab(np.array([STANDARD_COLOURS[s] for s in COLOUR_WORDS[w]], float) / 255.0)
    return None


def named_colour_distance(shades_lab: np.ndarray, lab: np.ndarray) -> float:
    """Distance of a colour (Lab, 3) to the nearest of a colour word's shades (S, 3), as :func:`colour_distance`."""
    return float(np.min(colour_distance(np.atleast_2d(shades_lab), np.asarray(lab))))


MIN_HUE_CHROMA = 15.0  # below this CIE chroma a colour is greyish and its hue means nothing


def hue_difference_deg(lab_a: np.ndarray, lab_b: np.ndarray) -> np.ndarray:
    """Absolute difference (0..180) of the a*b* hue angles of Lab colours (..., 3): shading changes lightness and
    chroma, much less the hue."""
    a, b = np.asarray(lab_a, float), np.asarray(lab_b, float)
    d = np.degrees(np.arctan2(a[..., 2], a[..., 1]) - np.arctan2(b[..., 2], b[..., 1]))
    return np.abs((d + 180.0) % 360.0 - 180.0)


# --- clusters --------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Cluster:
    """A connected, colour-coherent group of voxels above the table."""

    index: int
    points_world: np.ndarray  # (N, 3) voxel centres' member points
    pixel_index: np.ndarray  # (N,) flat pixel indices
    lab: np.ndarray  # (3,) median colour
    height_m: float  # top above the table
    footprint_area_m2: float
    rect_size_m: tuple[float, float]  # min-area rectangle (long, short)
    base_m: float = 0.0  # bottom (2nd percentile) above the table: about 0 for anything resting on it
    scatter: bool = False  # gathered from fragments (strewn pieces): only a deformable can be one

    @property
    def circularity(self) -> float:
        """Hull area / min-area rectangle area: about pi/4 for discs, 1 for rectangles."""
        a, b = self.rect_size_m
        return self.footprint_area_m2 / max(a * b, 1e-12)

    @property
    def elongation(self) -> float:
        a, b = self.rect_size_m
        return a / max(b, 1e-6)


def min_area_rectangle(xy: np.ndarray) -> tuple[np.ndarray, tuple[float, float], float, float]:
    """Minimum-area rectangle of 2D points (N, 2): centre (2,), size (along, across), angle (rad), hull area."""
    xy = np.asarray(xy, float)
    if len(xy) < 3:
        return xy.mean(0) if len(xy) else np.zeros(2), (1e-3, 1e-3), 0.0, 1e-6
    try:
        hull = ConvexHull(xy)
    except Exception:  # degenerate (collinear) footprint
        c = xy.mean(0)
        return c, (float(np.ptp(xy[:, 0])) + 1e-3, float(np.ptp(xy[:, 1])) + 1e-3), 0.0, 1e-6
    H = xy[hull.vertices]
    e = np.diff(np.vstack([H, H[:1]]), axis=0)
    ang = np.unique(np.mod(np.arctan2(e[:, 1], e[:, 0]), np.pi / 2))
    c, s = np.cos(ang), np.sin(ang)
    R = np.stack([np.stack([c, s], -1), np.stack([-s, c], -1)], 1)  # (A, 2, 2) world->rect
    proj = np.einsum("aij,nj->ani", R, H)
    lo, hi = proj.min(1), proj.max(1)
    area = np.prod(hi - lo, axis=1)
    k = int(np.argmin(area))
    size = hi[k] - lo[k]
    centre = R[k].T @ ((hi[k] + lo[k]) / 2)
    theta = float(ang[k])
    if size[1] > size[0]:  # report the long side first
        size = size[::-1]
        theta += np.pi / 2
    theta = float((theta + np.pi / 2) % np.pi - np.pi / 2)
    return centre, (float(size[0]), float(size[1])), theta, float(hull.volume)


class SegmenterConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    plane_threshold_m: float = Field(0.005, gt=0)
    above_table_m: float = Field(0.006, ge=0)  # points lower than this above the plane are table
    max_height_m: float = Field(0.5, gt=0)  # ignore the robot and anything high above the table
    voxel_m: float = Field(0.005, gt=0)
    link_m: float = Field(0.0125, gt=0)  # voxels closer than this are neighbours
    # Neighbouring voxels link only if their rg-chromaticity (shading-invariant) and lightness are close.
    max_chroma_step: float = Field(0.05, gt=0)
    max_lightness_step: float = Field(35.0, gt=0)
    min_cluster_voxels: int = Field(12, ge=1)
    # Components smaller than min_cluster_voxels (but at least this many voxels) are fragments: fragments of
    # one colour together form one scattered cluster (beans strewn over a box floor or left on the table).
    min_fragment_voxels: int = Field(2, ge=1)
    fragment_reach_m: float = Field(0.15, gt=0)  # a scatter's pieces lie within this of its largest piece
    min_scatter_voxels: int = Field(4, ge=1)  # a scatter needs this many voxels in all
    # A query that names a colour ("purple box") never takes a cluster farther than this from it (Lab
    # distance); without the cap the assignment hands a missing object the best of the wrong clusters.
    max_named_colour_distance: float = Field(45.0, gt=0)
    region_xy_m: tuple[tuple[float, float], tuple[float, float]] | None = None  # optional ((x0,x1),(y0,y1))
    # Robot self-filter: points within this distance of the gripper (palm and jaws at the observation's
    # proprioceptive pose and width, and the wrist column above the palm) are the robot, not the scene.
    # None: off (a gripper above a dark pile otherwise joins it as "beans").
    self_filter_margin_m: float | None = Field(0.01, ge=0)
    absorb_colour: float = Field(20.0, gt=0)  # deformables also take unclaimed clusters this close in colour
    # An open container's parts too low to clear above_table_m (a tray's floor, a dustpan's ramp) join its mask:
    # table-level pixels of its hue (within this many degrees) within its footprint's rectangle + 1 cm.
    container_low_hue_deg: float | None = Field(15.0, gt=0)  # None: off
    # A plural group's member matches its reference's cluster within these ratios of height and footprint.
    group_height_ratio: float = Field(1.45, gt=1)
    group_width_ratio: float = Field(1.6, gt=1)
    group_circularity_step: float = Field(0.15, gt=0)
    seed: int = 0


@dataclass(frozen=True, eq=False)
class TableScene:
    """What the tabletop segmenter found, kept for reconstruction and the diagnostics."""

    plane: Plane
    clusters: tuple[Cluster, ...]
    table_xy_bounds_m: tuple[tuple[float, float], tuple[float, float]]
    assignment: dict[str, tuple[int, ...]] = field(default_factory=dict)  # query name -> cluster indices
    costs: dict[str, float] = field(default_factory=dict)


def robot_points(points_world: np.ndarray, gripper: GripperState, margin_m: float = 0.01,
                 wrist_m: float = 0.5) -> np.ndarray:
    """Which points (N, 3), world metres, lie on the robot: within ``margin_m`` of the palm or a jaw at the
    proprioceptive TCP pose and width, or in the column ``wrist_m`` long above the palm (the wrist and arm)."""
    from simpact.sim import gripper_geometry as gg

    P = np.asarray(points_world, float)
    R = geo.quat_to_matrix(np.asarray(gripper.pose.quat_wxyz, float))
    p = np.asarray(gripper.pose.position, float)
    palm = np.asarray(gg.PALM_HALF_EXTENTS_M, float)
    wrist_half = np.array([palm[0], palm[1], wrist_m / 2])
    boxes = [*gg.finger_boxes(p, gripper.pose.quat_wxyz, gripper.width_m, gripper.tool),
             gg.OrientedBox(p + R @ np.array([0.0, 0.0, gg.PALM_Z_CENTER_M]), R, palm),
             gg.OrientedBox(p + R @ np.array([0.0, 0.0, gg.PALM_Z_CENTER_M - palm[2] - wrist_m / 2]), R, wrist_half)]
    hit = np.zeros(len(P), bool)
    for b in boxes:
        local = (P - b.center_m) @ b.R_world_box
        hit |= np.all(np.abs(local) <= b.half_extents_m + margin_m, axis=1)
    return hit


def find_clusters(obs: Observation, cfg: SegmenterConfig) -> TableScene:
    """Table plane, then colour-coherent connected clusters of the points above it (the robot filtered out)."""
    P = obs.points_world().reshape(-1, 3)
    valid = np.isfinite(P[:, 2])
    if cfg.self_filter_margin_m is not None:
        valid &= ~robot_points(np.nan_to_num(P), obs.gripper, cfg.self_filter_margin_m)
    idx = np.flatnonzero(valid)
    Pv = P[valid]
    plane, inl = fit_table_plane(Pv, cfg.plane_threshold_m, seed=cfg.seed)
    tb = Pv[inl]
    bounds = ((float(tb[:, 0].min()), float(tb[:, 0].max())), (float(tb[:, 1].min()), float(tb[:, 1].max())))
    h = plane.height(Pv)
    above = (h > cfg.above_table_m) & (h < cfg.max_height_m)
    # Only points over the table's extent (not the floor or the robot beyond it).
    above &= (Pv[:, 0] >= bounds[0][0]) & (Pv[:, 0] <= bounds[0][1])
    above &= (Pv[:, 1] >= bounds[1][0]) & (Pv[:, 1] <= bounds[1][1])
    if cfg.region_xy_m is not None:
        (x0, x1), (y0, y1) = cfg.region_xy_m
        above &= (Pv[:, 0] >= x0) & (Pv[:, 0] <= x1) & (Pv[:, 1] >= y0) & (Pv[:, 1] <= y1)
    A, pix = Pv[above], idx[above]
    if len(A) == 0:
        return TableScene(plane, (), bounds)
    lab = rgb_to_lab(obs.rgb.reshape(-1, 3)[pix].astype(float))
    key = np.floor(A / cfg.voxel_m).astype(np.int64)
    key -= key.min(0)
    span = key.max(0) + 1
    flat = (key[:, 0] * span[1] + key[:, 1]) * span[2] + key[:, 2]  # one int per voxel: 1-D unique is fast
    _, vox_of, counts = np.unique(flat, return_inverse=True, return_counts=True)
    vox_of = vox_of.ravel()
    nv = len(counts)
    centre = np.zeros((nv, 3))
    np.add.at(centre, vox_of, A)
    centre /= counts[:, None]
    vlab = np.zeros((nv, 3))
    np.add.at(vlab, vox_of, lab)
    vlab /= counts[:, None]
    vrgb = np.zeros((nv, 3))
    np.add.at(vrgb, vox_of, obs.rgb.reshape(-1, 3)[pix].astype(float) + 1.0)
    chroma = vrgb[:, :2] / vrgb.sum(1, keepdims=True)
    pairs = cKDTree(centre).query_pairs(cfg.link_m, output_type="ndarray")
    if len(pairs):
        a, b = pairs[:, 0], pairs[:, 1]
        keep = (np.linalg.norm(chroma[a] - chroma[b], axis=1) < cfg.max_chroma_step) & (
            np.abs(vlab[a, 0] - vlab[b, 0]) < cfg.max_lightness_step)
        pairs = pairs[keep]
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(nv, nv)) if len(pairs) else \
        coo_matrix((nv, nv))
    ncomp, comp = connected_components(g, directed=False)
    sizes = np.bincount(comp, minlength=ncomp)
    clusters = []
    hA = plane.height(A)
    comp_of_point = comp[vox_of]
    groups = [(comp_of_point == c, False) for c in np.flatnonzero(sizes >= cfg.min_cluster_voxels)]
    frag = np.flatnonzero((sizes >= cfg.min_fragment_voxels) & (sizes < cfg.min_cluster_voxels))
    if len(frag):
        # Scattered pieces of one colour near each other: greedy grouping, largest fragment first, by median
        # colour and distance to that fragment. Pieces of the table's own colour are depth noise, not objects.
        flab = np.array([np.median(lab[comp_of_point == c], axis=0) for c in frag])
        fxy = np.array([np.median(A[comp_of_point == c, :2], axis=0) for c in frag])
        table_lab = rgb_to_lab(np.median(obs.rgb.reshape(-1, 3)[idx[inl]].astype(float), axis=0))
        left = colour_distance(flab, table_lab) >= cfg.absorb_colour / 2
        for i in np.argsort(-sizes[frag]):
            if not left[i]:
                continue
            same = left & (colour_distance(flab, flab[i]) < cfg.absorb_colour / 2) & (
                np.linalg.norm(fxy - fxy[i], axis=1) < cfg.fragment_reach_m)
            left &= ~same
            if sizes[frag[same]].sum() >= cfg.min_scatter_voxels:
                groups.append((np.isin(comp_of_point, frag[same]), True))
    for sel, scattered in groups:
        pts = A[sel]
        xy = pts[:, :2]
        _, rect, _, area = min_area_rectangle(xy)
        bright = lab[sel][lab[sel][:, 0] >= np.median(lab[sel][:, 0])]  # lit faces carry the true colour
        clusters.append(Cluster(index=len(clusters), points_world=pts, pixel_index=pix[sel],
                                lab=np.median(bright, axis=0), height_m=float(np.percentile(hA[sel], 98)),
                                footprint_area_m2=area, rect_size_m=rect,
                                base_m=float(np.percentile(hA[sel], 2)), scatter=scattered))
    return TableScene(plane, tuple(clusters), bounds)


ROPE_WORDS = ("rope", "cable", "string", "cord")


def is_rope_name(name: str) -> bool:
    """Whether an object name means a rope-like (long, thin) deformable."""
    return any(w in name.lower() for w in ROPE_WORDS)


def _shape_cost(q: ObjectQuery, c: Cluster) -> float:
    """0 for a cluster that looks like the query's class, up to about 1 for one that does not."""
    name = q.name.lower()
    if q.kind == "deformable":
        grounded = float(np.clip((c.base_m - 0.01) / 0.02, 0.0, 1.0))  # lies on the table, not hangs above it
        if is_rope_name(name):
            return float(np.clip(1.0 - (c.elongation - 2.0) / 6.0, 0.0, 1.0)) + grounded  # long and thin
        # Blobs and piles (dough, beans): not long, resting on the table, and low and flat (lower than wide),
        # unlike the upright primitives around them. A heuristic of the offline path, which matters most when
        # the name has no colour word ("the Play-Doh"); a VLM or foundation segmenter would name the object.
        flat = float(np.clip((c.height_m / max(c.rect_size_m[1], 1e-6) - 0.9) / 0.3, 0.0, 1.0))
        cost = 0.3 * float(np.clip((c.elongation - 2.5) / 3.0, 0.0, 1.0)) + grounded + 0.5 * flat
        if name_colour(q.name) is None:
            # No colour to go by: a hand-rolled lump or log is not the near-square or round footprint of a
            # manufactured block, can or ball (the primitives around it).
            cost += 0.4 * float(np.clip((1.6 - c.elongation) / 0.3, 0.0, 1.0))
        return cost
    if q.shape in ("cylinder", "bowl", "sphere"):
        return float(np.clip(abs(c.circularity - np.pi / 4) / 0.2, 0.0, 1.0))
    if q.shape in ("box", "open_box"):
        return float(np.clip((1.0 - c.circularity) / 0.2, 0.0, 1.0))
    return 0.0


def similar_class(ref: Cluster, c: Cluster, height_ratio: float = 1.45, width_ratio: float = 1.6,
                  circularity_step: float = 0.15) -> bool:
    """Whether cluster ``c`` has the shape and size class of ``ref`` (height, footprint width, roundness).

    Heights and the footprint's long side survive partial occlusion by a neighbour better than areas do.
    """
    def within(a: float, b: float, r: float) -> bool:
        return max(a, b) <= r * max(min(a, b), 1e-6)

    return (within(c.height_m, ref.height_m, height_ratio)
            and within(c.rect_size_m[0], ref.rect_size_m[0], width_ratio)
            and abs(c.circularity - ref.circularity) <= circularity_step)


def assign(queries: Sequence[ObjectQuery], clusters: Sequence[Cluster], absorb_colour: float = 20.0,
           config: SegmenterConfig | None = None) -> tuple[dict[str, tuple[int, ...]], dict[str, float]]:
    """Assign each query one cluster (Hungarian, on colour and shape costs); plural group queries then take
    every unclaimed cluster of their reference's class (one member each); deformables last absorb the
    unclaimed clusters of their colour (a rope split by an occluder, a scattered pile of beans)."""
    if not clusters or not queries:
        return {}, {}
    cfg = config or SegmenterConfig()
    single = [q for q in queries if not q.plural]
    cost = np.zeros((len(single), len(clusters)))
    for i, q in enumerate(single):
        ref = name_colour(q.name)
        for j, c in enumerate(clusters):
            col = 0.0 if ref is None else named_colour_distance(ref, c.lab) / 40.0
            size_bonus = -0.05 * np.log1p(len(c.points_world) / 500.0)  # prefer larger clusters on ties
            cost[i, j] = col + 0.5 * _shape_cost(q, c) + size_bonus
    far = np.zeros_like(cost, bool)
    for i, q in enumerate(single):
        if q.kind != "deformable":  # a rigid object is one connected piece, never a scatter of fragments
            far[i] = [c.scatter for c in clusters]
        ref = name_colour(q.name)
        if ref is None:
            continue
        d = np.array([named_colour_distance(ref, c.lab) for c in clusters])
        far[i] |= d > cfg.max_named_colour_distance
        if q.kind == "deformable" and not is_rope_name(q.name):
            # A pile or lump is lower than wide: an upright object of a merely similar colour is not it.
            upright = np.array([c.height_m > 1.2 * max(c.rect_size_m[1], 1e-6) for c in clusters])
            far[i] |= upright & (d > absorb_colour)
    rows, cols = linear_sum_assignment(np.where(far, cost + 1e3, cost))
    pairs = [(i, j) for i, j in zip(rows, cols, strict=True) if not far[i, j]]
    out = {single[i].name: (int(clusters[j].index),) for i, j in pairs}
    costs = {single[i].name: float(cost[i, j]) for i, j in pairs}
    claimed = {j for v in out.values() for j in v}
    manipulated = next((q.name for q in single if q.role == "manipulated"), single[0].name if single else None)
    for q in queries:
        if not q.plural:
            continue
        like = q.similar_to or manipulated
        if like not in out:
            continue
        ref = clusters[out[like][0]]
        members = [c for c in clusters if c.index not in claimed and not c.scatter and similar_class(
            ref, c, cfg.group_height_ratio, cfg.group_width_ratio, cfg.group_circularity_step)]
        members.sort(key=lambda c: float(np.median(c.points_world[:, 1])))  # a stable order: along world y
        members = members[: q.max_members]
        if members:
            out[q.name] = tuple(c.index for c in members)
            costs[q.name] = 0.0
            claimed.update(out[q.name])
    for q in single:
        if q.shape != "open_box" or q.name not in out:
            continue
        # A container seen from above can fall apart into pieces (a dustpan's wing beside its shaded tray): its
        # unclaimed pieces of the same hue within 3 cm join it. Hue (the a*b* angle), since shading changes
        # lightness and chroma between a lit wing and a shaded tray.
        first = clusters[out[q.name][0]]
        tree = cKDTree(first.points_world[:, :2])

        def same_hue(lab_a, lab_b) -> bool:
            if min(np.hypot(*lab_a[1:]), np.hypot(*lab_b[1:])) < MIN_HUE_CHROMA:  # greyish: hue undefined
                return colour_distance(lab_a, lab_b) < absorb_colour
            return bool(hue_difference_deg(lab_a, lab_b) < 15.0)

        extra = tuple(c.index for c in clusters
                      if c.index not in claimed and same_hue(first.lab, c.lab)
                      and float(tree.query(c.points_world[:, :2])[0].min()) < 0.03)
        out[q.name] += extra
        claimed.update(extra)
    for q in single:
        if q.kind != "deformable" or q.name not in out:
            continue
        lab0 = clusters[out[q.name][0]].lab
        # Only pieces that look like the same stuff (a rope's other part, a stray pile of beans), not an
        # upright object that happens to share the colour.
        extra = tuple(c.index for c in clusters
                      if c.index not in claimed and colour_distance(lab0, c.lab) < absorb_colour
                      and _shape_cost(q, c) <= 0.25)
        out[q.name] += extra
        claimed.update(extra)
    return out, costs


def container_low_pixels(obs: Observation, plane: Plane, container: Sequence[Cluster], cfg: SegmenterConfig,
                         margin_m: float = 0.01) -> np.ndarray:
    """Flat pixel indices of an open container's parts at table level: its floor and a ramp, thinner than the
    ``above_table_m`` that keeps depth noise out of the clusters, found by colour instead of height.

    The pixels lie within ``plane_threshold_m`` below to ``above_table_m`` above the table, inside the
    minimum-area rectangle of the container's clusters (its walls, wings) grown by ``margin_m``, and share its hue
    (within ``container_low_hue_deg``; the table's own colour differs). A greyish container has no usable hue and
    gets none.
    """
    pts = np.vstack([c.points_world for c in container])
    lab_ref = np.median(np.vstack([c.lab for c in container]), axis=0)
    if cfg.container_low_hue_deg is None or np.hypot(*lab_ref[1:]) < MIN_HUE_CHROMA:
        return np.zeros(0, np.int64)
    centre, (a, b), theta, _ = min_area_rectangle(pts[:, :2])
    P = obs.points_world().reshape(-1, 3)
    idx = np.flatnonzero(np.isfinite(P[:, 2]))
    c, s = np.cos(theta), np.sin(theta)
    local = (P[idx, :2] - centre) @ np.array([[c, -s], [s, c]])  # into the rectangle's frame
    near = np.all(np.abs(local) <= np.array([a, b]) / 2 + margin_m, axis=1)
    idx = idx[near]
    h = plane.height(P[idx])
    idx = idx[(h > -cfg.plane_threshold_m) & (h <= cfg.above_table_m)]
    lab = rgb_to_lab(obs.rgb.reshape(-1, 3)[idx].astype(float))
    same = (np.hypot(lab[:, 1], lab[:, 2]) >= MIN_HUE_CHROMA) & (
        hue_difference_deg(lab, lab_ref) < cfg.container_low_hue_deg)
    return idx[same]


class TabletopSegmenter:
    """The offline default segmenter (see the module docstring). ``last_scene`` keeps the plane and clusters."""

    def __init__(self, config: SegmenterConfig | None = None):
        self.config = config or SegmenterConfig()
        self.last_scene: TableScene | None = None

    def segment(self, observation: Observation, queries: Sequence[ObjectQuery]) -> tuple[Segment, ...]:
        ts = find_clusters(observation, self.config)
        amap, costs = assign(queries, ts.clusters, self.config.absorb_colour, self.config)
        self.last_scene = TableScene(ts.plane, ts.clusters, ts.table_xy_bounds_m, amap, costs)
        H, W = observation.depth_m.shape
        segs = []
        for q in queries:
            if q.name not in amap:
                continue
            score = float(1.0 / (1.0 + max(costs[q.name], 0.0)))
            if q.plural:
                for k, j in enumerate(amap[q.name]):
                    mask = np.zeros(H * W, bool)
                    mask[ts.clusters[j].pixel_index] = True
                    segs.append(Segment(q.name, mask.reshape(H, W), score, member=k))
                continue
            mask = np.zeros(H * W, bool)
            for j in amap[q.name]:
                mask[ts.clusters[j].pixel_index] = True
            if q.shape == "open_box":
                mask[container_low_pixels(observation, ts.plane, [ts.clusters[j] for j in amap[q.name]],
                                          self.config)] = True
            segs.append(Segment(q.name, mask.reshape(H, W), score))
        return tuple(segs)


# --- foundation-model plug-in ------------------------------------------------------------------------------
# A detector maps (rgb, text prompts) to [(prompt index, box xyxy pixels, score)], a mask predictor maps
# (rgb, box) to an (H, W) bool mask. GroundingDINO + SAM2 is one such pair.
Detector = Callable[[np.ndarray, Sequence[str]], Sequence[tuple[int, tuple[float, float, float, float], float]]]
MaskPredictor = Callable[[np.ndarray, tuple[float, float, float, float]], np.ndarray]


class FoundationSegmenter:
    """Open-vocabulary segmentation from a text-prompted detector and a box-prompted mask model.

    For each query, the best-scoring box is turned into a mask (for a plural group query, every box above
    ``min_score`` that is not the box of another query, one member each); pixels with no valid depth are
    dropped (the mask feeds 3D steps). Build one with :func:`load_grounded_sam2` or pass your own callables.
    """

    def __init__(self, detector: Detector, mask_predictor: MaskPredictor, min_score: float = 0.25):
        self.detector, self.mask_predictor, self.min_score = detector, mask_predictor, min_score

    def segment(self, observation: Observation, queries: Sequence[ObjectQuery]) -> tuple[Segment, ...]:
        prompts = [q.name for q in queries]
        best: dict[int, tuple[tuple[float, float, float, float], float]] = {}
        group: dict[int, list[tuple[tuple[float, float, float, float], float]]] = {}
        for qi, box, score in self.detector(observation.rgb, prompts):
            box = tuple(float(v) for v in box)
            if score < self.min_score:
                continue
            if queries[qi].plural:
                group.setdefault(qi, []).append((box, float(score)))
            elif qi not in best or score > best[qi][1]:
                best[qi] = (box, float(score))
        out = []
        valid = np.isfinite(observation.depth_m)

        def mask_of(box):
            m = np.asarray(self.mask_predictor(observation.rgb, box), bool)
            if m.shape != valid.shape:
                raise PerceptionError(f"mask predictor returned shape {m.shape}, expected {valid.shape}")
            return m & valid

        for qi, (box, score) in sorted(best.items()):
            out.append(Segment(prompts[qi], mask_of(box), score))
        taken = [b for b, _ in best.values()]
        for qi, hits in sorted(group.items()):
            k = 0
            for box, score in sorted(hits, key=lambda h: -h[1]):
                if any(_iou(box, t) > 0.5 for t in taken) or k >= queries[qi].max_members:
                    continue
                taken.append(box)
                out.append(Segment(prompts[qi], mask_of(box), score, member=k))
                k += 1
        return tuple(out)


def _iou(a: tuple[float, float, float, float], b: tuple[float, float, float, float]) -> float:
    """Intersection over union of two xyxy boxes."""
    w = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    h = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = w * h
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def load_grounded_sam2(checkpoint_dir: str | Path, device: str = "cpu") -> FoundationSegmenter:
    """GroundingDINO (transformers format) + SAM2 from local files only; no download is ever attempted.

    ``checkpoint_dir`` must hold ``grounding-dino/`` (a transformers model folder), ``sam2.pt`` and
    ``sam2.yaml``. Needs the ``foundation`` extra (torch, transformers, sam2).
    """
    from simpact._optional import require

    d = Path(checkpoint_dir)
    need = [d / "grounding-dino", d / "sam2.pt", d / "sam2.yaml"]
    missing = [str(p) for p in need if not p.exists()]
    if missing:
        raise ConfigError(f"GroundedSAM2 checkpoint folder lacks {missing}; put the weights there (no downloads)")
    torch = require("torch", "GroundedSAM2")
    transformers = require("transformers", "GroundedSAM2")
    build_sam = require("sam2.build_sam", "GroundedSAM2")
    predictor_mod = require("sam2.sam2_image_predictor", "GroundedSAM2")
    proc = transformers.AutoProcessor.from_pretrained(d / "grounding-dino", local_files_only=True)
    det = transformers.AutoModelForZeroShotObjectDetection.from_pretrained(d / "grounding-dino",
                                                                           local_files_only=True).to(device)
    sam = predictor_mod.SAM2ImagePredictor(build_sam.build_sam2(str(d / "sam2.yaml"), str(d / "sam2.pt"),
                                                                device=device))

    def detector(rgb, prompts):
        text = ". ".join(p.lower() for p in prompts) + "."
        inputs = proc(images=rgb, text=text, return_tensors="pt").to(device)
        with torch.no_grad():
            outputs = det(**inputs)
        res = proc.post_process_grounded_object_detection(outputs, inputs.input_ids, threshold=0.25,
                                                          text_threshold=0.25, target_sizes=[rgb.shape[:2]])[0]
        hits = []
        for box, score, label in zip(res["boxes"].tolist(), res["scores"].tolist(), res["labels"], strict=False):
            qi = next((i for i, p in enumerate(prompts) if p.lower() in str(label) or str(label) in p.lower()), None)
            if qi is not None:
                hits.append((qi, tuple(box), float(score)))
        return hits

    def predictor(rgb, box):
        sam.set_image(rgb)
        masks, _, _ = sam.predict(box=np.asarray(box)[None], multimask_output=False)
        return np.asarray(masks[0]) > 0.5

    return FoundationSegmenter(detector, predictor)
