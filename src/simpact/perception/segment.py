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

Third-party scenes (docs/perception.md, "Scenes that are not the lab"): the rest of a robot in view (links
connected to the hand above its palm or to the base's column, or hanging with the space under them seen empty)
and the table's own rim are never objects; each cluster's support is the highest level surface under it (a bin's
floor); a noun with a typical size ("can", "puck", "wall") matches by shape and size as well as colour.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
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
    residual_m: float = 0.0  # robust spread (1.4826 MAD) of the inliers' distances: the depth noise on the table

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


def fit_table_plane(
    points_world: np.ndarray,
    threshold_m: float = 0.005,
    iterations: int = 200,
    subset: int = 5000,
    max_tilt_deg: float = 30.0,
    seed: int = 0,
    up: np.ndarray = _Z_UP,
    min_band_m: float = 0.001,
) -> tuple[Plane, np.ndarray]:
    """RANSAC for the dominant plane among points (N, 3) whose normal is within ``max_tilt_deg`` of ``up`` (the
    world's z by default; the world's up expressed in the points' own frame otherwise, e.g. a camera's).

    Hypotheses are scored on a random subset of ``subset`` points (scoring all 250k costs seconds), the best is
    refit by SVD on all its inliers (twice). Where the depth is much cleaner than the threshold (four robust
    sigmas of the inliers' distances, at least ``min_band_m``, below it) the refit uses that narrower band, so that
    things lying within the threshold of the table do not tilt it. Returns the plane and the inlier mask (N,).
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
    r = P @ normal - off
    inl = np.abs(r) < threshold_m
    sigma = 1.4826 * float(np.median(np.abs(r[inl])))
    band = max(4.0 * sigma, min_band_m)
    if band < threshold_m:
        # Clean depth (a rendered or a very good sensor): the threshold's band takes in what lies on the table
        # (a robot's base plate, a rim's foot) and tilts the refit; refit on the table's own spread instead.
        for _ in range(2):
            normal, off = _svd_plane(P[np.abs(P @ normal - off) < band], up)
        r = P @ normal - off
        sigma = 1.4826 * float(np.median(np.abs(r[np.abs(r) < band])))
        inl = np.abs(r) < threshold_m
    return Plane(normal=normal, offset_m=off, inlier_fraction=float(inl.mean()), residual_m=sigma), inl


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
    "white": (255, 255, 255),
    "whitesmoke": (245, 245, 245),
    "ghostwhite": (248, 248, 255),
    "snow": (255, 250, 250),
    "ivory": (255, 255, 240),
    "black": (0, 0, 0),
    "gray": (128, 128, 128),
    "dimgray": (105, 105, 105),
    "darkgray": (169, 169, 169),
    "silver": (192, 192, 192),
    "red": (255, 0, 0),
    "darkred": (139, 0, 0),
    "firebrick": (178, 34, 34),
    "crimson": (220, 20, 60),
    "hotpink": (255, 105, 180),
    "deeppink": (255, 20, 147),
    "palevioletred": (219, 112, 147),
    "orange": (255, 165, 0),
    "darkorange": (255, 140, 0),
    "coral": (255, 127, 80),
    "yellow": (255, 255, 0),
    "gold": (255, 215, 0),
    "green": (0, 128, 0),
    "darkgreen": (0, 100, 0),
    "forestgreen": (34, 139, 34),
    "seagreen": (46, 139, 87),
    "mediumseagreen": (60, 179, 113),
    "limegreen": (50, 205, 50),
    "blue": (0, 0, 255),
    "mediumblue": (0, 0, 205),
    "royalblue": (65, 105, 225),
    "dodgerblue": (30, 144, 255),
    "cornflowerblue": (100, 149, 237),
    "steelblue": (70, 130, 180),
    "purple": (128, 0, 128),
    "rebeccapurple": (102, 51, 153),
    "mediumpurple": (147, 112, 219),
    "darkmagenta": (139, 0, 139),
    "violet": (238, 130, 238),
    "darkviolet": (148, 0, 211),
    "blueviolet": (138, 43, 226),
    "brown": (165, 42, 42),
    "saddlebrown": (139, 69, 19),
    "sienna": (160, 82, 45),
    "chocolate": (210, 105, 30),
    "peru": (205, 133, 63),
    "beige": (245, 245, 220),
    "tan": (210, 180, 140),
    "wheat": (245, 222, 179),
    "cyan": (0, 255, 255),
    "darkcyan": (0, 139, 139),
    "darkturquoise": (0, 206, 209),
    "xkcd:dark brown": (52, 28, 2),
}
# The colour words of object names ("pink bowl"), each with the standard shades a person calls by that word: its
# own keyword and its darker or deeper variants, so that a shaded surface finds one near it. The chromatic words
# leave out the pale tints (L* over 70 with CIE chroma under 30, as CSS "pink" itself, L* 84 and chroma 24): a
# grey surface in light reaches them.
# A material with a typical colour counts as a word too ("coffee": roasted beans are dark brown).
COLOUR_WORDS: dict[str, tuple[str, ...]] = {
    "white": ("white", "whitesmoke", "ghostwhite", "snow", "ivory"),
    "black": ("black",),
    "grey": ("gray", "dimgray", "darkgray", "silver"),
    "gray": ("gray", "dimgray", "darkgray", "silver"),
    "red": ("red", "darkred", "firebrick", "crimson"),
    "pink": ("hotpink", "deeppink", "palevioletred"),
    "orange": ("orange", "darkorange", "coral"),
    "yellow": ("yellow", "gold"),
    "green": ("green", "darkgreen", "forestgreen", "seagreen", "mediumseagreen", "limegreen"),
    "blue": ("blue", "mediumblue", "royalblue", "dodgerblue", "cornflowerblue", "steelblue"),
    "purple": ("purple", "rebeccapurple", "mediumpurple", "darkmagenta"),
    "violet": ("violet", "darkviolet", "blueviolet"),
    "brown": ("brown", "saddlebrown", "sienna", "chocolate", "peru"),
    "beige": ("beige", "tan", "wheat"),
    "cyan": ("cyan", "darkcyan", "darkturquoise"),
    "coffee": ("saddlebrown", "xkcd:dark brown"),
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


def name_colours(name: str) -> list[np.ndarray]:
    """Lab shades of every colour word in an object name, in order ("red and blue peg": red's, then blue's)."""
    out = []
    for w in name.lower().replace("-", " ").split():
        if w in COLOUR_WORDS:
            out.append(rgb_to_lab(np.array([STANDARD_COLOURS[s] for s in COLOUR_WORDS[w]], float) / 255.0))
    return out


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
    support_m: float = 0.0  # height above the table of the surface it rests on (a bin's floor); 0: the table
    support_index: int | None = None  # the cluster that surface belongs to, None for the table or an unseen one
    robot: str = ""  # for the robot's clusters (TableScene.robot): why it is the robot

    @property
    def height_above_support_m(self) -> float:
        return self.height_m - self.support_m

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
    # A query whose noun has a typical size (``NOUN_PRIORS``: "can", "puck", "wall") never takes a cluster more
    # than 2**this times outside its ranges (2.5 times).
    max_size_excess: float = Field(1.32, gt=0)
    region_xy_m: tuple[tuple[float, float], tuple[float, float]] | None = None  # optional ((x0,x1),(y0,y1))
    # Robot self-filter: points within this distance of the gripper (palm and jaws at the observation's
    # proprioceptive pose and width, and the wrist column above the palm) are the robot, not the scene.
    # None: off (a gripper above a dark pile otherwise joins it as "beans").
    self_filter_margin_m: float | None = Field(0.01, ge=0)
    # The robot's other parts in view (with the self-filter on): clusters connected to the hand or the base, or
    # hanging unsupported, are the robot (``robot_reason``). The base's column is this wide around robot_base.
    robot_rules: bool = True
    robot_base_radius_m: float = Field(0.08, gt=0)
    unsupported_gap_m: float = Field(0.02, gt=0)  # a cluster this far above its support may be hanging
    # Supports: the surface an object rests on is looked for this far around its footprint; a level needs this
    # many points.
    support_reach_m: float = Field(0.03, gt=0)
    support_min_points: int = Field(15, ge=1)
    # A cluster at least this long with 90 % of its points within 3 cm of the table top's outline is the table's
    # own rim or fence, not an object. None: off.
    rim_min_length_m: float | None = Field(0.1, gt=0)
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
    robot: tuple[Cluster, ...] = ()  # the clusters found to be the robot (never assigned to a query)
    robot_pixels: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))  # flat: self-filter + robot
    rim: tuple[Cluster, ...] = ()  # the table's own rim or fence along its outline (never assigned to a query)


def _gripper_boxes(gripper: GripperState, wrist_m: float = 0.5) -> tuple[list, list]:
    """The jaws' boxes and the palm's and wrist column's boxes at the proprioceptive TCP pose and width."""
    from simpact.sim import gripper_geometry as gg

    R = geo.quat_to_matrix(np.asarray(gripper.pose.quat_wxyz, float))
    p = np.asarray(gripper.pose.position, float)
    palm = np.asarray(gg.PALM_HALF_EXTENTS_M, float)
    wrist_half = np.array([palm[0], palm[1], wrist_m / 2])
    jaws = gg.finger_boxes(p, gripper.pose.quat_wxyz, gripper.width_m, gripper.tool)
    hand = [
        gg.OrientedBox(p + R @ np.array([0.0, 0.0, gg.PALM_Z_CENTER_M]), R, palm),
        gg.OrientedBox(p + R @ np.array([0.0, 0.0, gg.PALM_Z_CENTER_M - palm[2] - wrist_m / 2]), R, wrist_half),
    ]
    return jaws, hand


def _in_boxes(P: np.ndarray, boxes, margin_m: float) -> np.ndarray:
    hit = np.zeros(len(P), bool)
    for b in boxes:
        D = P - b.center_m
        inside = np.ones(len(P), bool)
        for k in range(3):  # one axis at a time: (N, 3) @ (3, 3) is slow in numpy
            inside &= np.abs(np.einsum("ij,j->i", D, b.R_world_box[:, k])) <= b.half_extents_m[k] + margin_m
        hit |= inside
    return hit


def robot_points(
    points_world: np.ndarray, gripper: GripperState, margin_m: float = 0.01, wrist_m: float = 0.5
) -> np.ndarray:
    """Which points (N, 3), world metres, lie on the robot: within ``margin_m`` of the palm or a jaw at the
    proprioceptive TCP pose and width, or in the column ``wrist_m`` long above the palm (the wrist and arm)."""
    jaws, hand = _gripper_boxes(gripper, wrist_m)
    return _in_boxes(np.asarray(points_world, float), [*jaws, *hand], margin_m)


def grip_box(gripper: GripperState, margin_m: float = 0.01):
    """The space between the jaws (an oriented box, grown by ``margin_m`` along the fingers), where a held object
    is."""
    from simpact.sim import gripper_geometry as gg

    jaw = gg.JAWS[gripper.tool]
    R = geo.quat_to_matrix(np.asarray(gripper.pose.quat_wxyz, float))
    c = np.asarray(gripper.pose.position, float) + R @ np.array([0.0, 0.0, jaw.z_center_m])
    half = np.array([jaw.half_extents_m[0] + margin_m, gripper.width_m / 2, jaw.half_extents_m[2] + margin_m])
    return gg.OrientedBox(c, R, half)


def palm_top_z(gripper: GripperState) -> float:
    """The highest point of the palm box (world z): an arm link reaches above it, an object beside the jaws does
    not."""
    _, hand = _gripper_boxes(gripper)
    b = hand[0]
    return float(b.center_m[2] + np.abs(b.R_world_box[2]) @ b.half_extents_m)


def _voxel_components(A: np.ndarray, voxel_m: float, link_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Geometric (colour-blind) connected components of points (N, 3): voxel of each point and component of each
    voxel."""
    key = np.floor(A / voxel_m).astype(np.int64)
    key -= key.min(0)
    span = key.max(0) + 1
    flat = (key[:, 0] * span[1] + key[:, 1]) * span[2] + key[:, 2]
    _, vox_of, counts = np.unique(flat, return_inverse=True, return_counts=True)
    vox_of = vox_of.ravel()
    centre = np.zeros((len(counts), 3))
    np.add.at(centre, vox_of, A)
    centre /= counts[:, None]
    pairs = cKDTree(centre).query_pairs(link_m, output_type="ndarray")
    n = len(counts)
    g = (
        coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
        if len(pairs)
        else coo_matrix((n, n))
    )
    return vox_of, connected_components(g, directed=False)[1]


@dataclass(frozen=True, eq=False)
class RobotComponents:
    """Which points above the table (any height, colour ignored) are geometrically connected to the robot: to the
    hand (palm and wrist column, the jaws themselves left out so that an object touching a jaw is not joined to
    the arm) or to the base (a column of ``base_radius_m`` over the robot base, when the observation has one)."""

    arm: np.ndarray  # (N,) bool over the points it was built from
    base: np.ndarray  # (N,) bool


def robot_components(
    P: np.ndarray, h: np.ndarray, gripper: GripperState, robot_base_xy: np.ndarray | None, cfg: SegmenterConfig
) -> RobotComponents:
    """:class:`RobotComponents` of points ``P`` (N, 3) with heights ``h`` (N,) above the table (the self-filtered
    points already removed)."""
    n = len(P)
    up = np.flatnonzero(h > cfg.above_table_m)
    arm, base = np.zeros(n, bool), np.zeros(n, bool)
    if len(up) == 0:
        return RobotComponents(arm, base)
    A = P[up]
    vox_of, comp = _voxel_components(A, cfg.voxel_m, cfg.link_m)
    comp_pt = comp[vox_of]
    _, hand = _gripper_boxes(gripper)
    seed_arm = _in_boxes(A, hand, (cfg.self_filter_margin_m or 0.0) + cfg.link_m)
    arm[up] = np.isin(comp_pt, np.unique(comp_pt[seed_arm]))
    if robot_base_xy is not None:
        seed_base = np.hypot(*(A[:, :2] - robot_base_xy).T) < cfg.robot_base_radius_m
        base[up] = np.isin(comp_pt, np.unique(comp_pt[seed_base]))
    return RobotComponents(arm, base)


def support_level(
    xy_obj: np.ndarray,
    base_m: float,
    xy_all: np.ndarray,
    h_all: np.ndarray,
    own: np.ndarray,
    cfg: SegmenterConfig,
    noise_m: float = 0.0,
) -> tuple[float, np.ndarray]:
    """The height above the table (m) of the surface an object rests on, and the indices (into ``xy_all``) of the
    points on that surface; 0.0 and none for the table itself.

    ``xy_obj`` (M, 2) is the object's footprint points, ``base_m`` its lowest visible height above the table,
    ``xy_all`` (N, 2) and ``h_all`` (N,) all other points that may support it (``own`` (N,) bool marks the object's
    own, left out). An object seen down to the clusters' cut (``above_table_m``) stands on the table. Otherwise the
    support is the highest horizontal surface, no higher than the base, within ``support_reach_m`` of the
    footprint: a peak of the heights' histogram (walls spread over many bins, a floor fills one), so a bin's or
    tray's floor, a raised part of the table, or the top of what it is stacked on.
    """
    bw = max(0.003, 2.0 * noise_m)
    if base_m <= cfg.above_table_m + bw or len(xy_obj) == 0:
        return 0.0, np.zeros(0, np.int64)
    r = cfg.support_reach_m
    lo, hi = xy_obj.min(0) - r, xy_obj.max(0) + r
    cand = np.all((xy_all >= lo) & (xy_all <= hi), axis=1) & ~own & (h_all <= base_m + bw) & (h_all > -bw)
    ci = np.flatnonzero(cand)
    if len(ci) < cfg.support_min_points:
        return 0.0, np.zeros(0, np.int64)
    src = xy_obj if len(xy_obj) <= 3000 else xy_obj[np.random.default_rng(0).choice(len(xy_obj), 3000, replace=False)]
    d = cKDTree(src).query(xy_all[ci], distance_upper_bound=r)[0]
    ci = ci[np.isfinite(d)]
    if len(ci) < cfg.support_min_points:
        return 0.0, np.zeros(0, np.int64)
    hc = h_all[ci]
    edges = np.arange(-bw, base_m + 2 * bw, bw)
    count = np.histogram(hc, edges)[0]
    for k in range(len(count) - 1, -1, -1):
        if (
            count[k] < cfg.support_min_points
            or count[k] < count[max(k - 1, 0)]
            or (k + 1 < len(count) and count[k] < count[k + 1])
        ):
            continue  # too few, or the shoulder of a level just beside it
        ring = np.r_[count[max(0, k - 7) : max(0, k - 1)], count[k + 2 : k + 8]]
        if len(ring) and count[k] < 3.0 * max(float(np.median(ring)), 1.0):
            continue  # part of a slope or a wall, not a level
        sel = np.abs(hc - (edges[k] + edges[k + 1]) / 2) <= bw
        Q = np.column_stack([xy_all[ci[sel]], hc[sel]])
        normal = np.linalg.eigh(np.cov((Q - Q.mean(0)).T))[1][:, 0]
        if abs(normal[2]) < np.cos(np.radians(35.0)):
            continue  # a band of a vertical face (an object's foot in another colour), not a floor
        level = float(np.median(hc[sel]))
        if level <= cfg.above_table_m:
            return 0.0, np.zeros(0, np.int64)
        return level, ci[sel]
    return 0.0, np.zeros(0, np.int64)


def mask_support(
    obs: Observation, plane: Plane, mask: np.ndarray, cfg: SegmenterConfig, exclude_pixels: np.ndarray | None = None
) -> tuple[float, np.ndarray]:
    """:func:`support_level` of a segment given as an image mask (H, W) (any segmenter's): the height above the
    table of the surface it rests on, and the flat pixel indices of that surface (none for the table). The robot's
    own pixels (``exclude_pixels``: ``TableScene.robot_pixels``) never support anything."""
    P = obs.points_world().reshape(-1, 3)
    ok = np.isfinite(P[:, 2])
    own = mask.ravel() & ok
    if exclude_pixels is not None and len(exclude_pixels):
        ok[exclude_pixels] = False
    ok |= own
    idx = np.flatnonzero(ok)
    h = plane.height(P[idx])
    mine = own[idx]
    if not mine.any():
        return 0.0, np.zeros(0, np.int64)
    hm = h[mine]
    hm = hm[hm > cfg.above_table_m]
    if len(hm) == 0:
        return 0.0, np.zeros(0, np.int64)
    level, at = support_level(
        P[idx][mine & (h > cfg.above_table_m), :2],
        float(np.percentile(hm, 2)),
        P[idx, :2],
        h,
        mine,
        cfg,
        plane.residual_m,
    )
    return level, idx[at]


def free_below(
    obs: Observation, low_points: np.ndarray, drops_m: Sequence[float], margin_m: float = 0.005, min_known: int = 5
) -> float | None:
    """Fraction of the space ``drops_m`` below ``low_points`` (N, 3), an object's lowest visible points, that the
    camera sees through (its ray ends farther away): near 1 for a thing hanging in the air, near 0 for one whose
    underside is hidden by its support or an occluder. None when too little of it is in view."""
    if len(low_points) == 0 or len(drops_m) == 0:
        return None
    S = np.vstack([np.asarray(low_points, float) - np.array([0.0, 0.0, d]) for d in drops_m])
    T = obs.camera.T
    Pc = (S - T[:3, 3]) @ T[:3, :3]
    ok = Pc[:, 2] > 0.05
    uv = obs.camera.intrinsics.project(Pc[ok])
    H, W = obs.depth_m.shape
    col, row = np.floor(uv[:, 0]).astype(int), np.floor(uv[:, 1]).astype(int)
    inside = (col >= 0) & (col < W) & (row >= 0) & (row < H)
    z = Pc[ok][inside, 2]
    D = obs.depth_m[row[inside], col[inside]]
    known = np.isfinite(D)
    free = known & (D > z + margin_m)
    hidden = known & (D < z - margin_m)
    if free.sum() + hidden.sum() < min_known:
        return None
    return float(free.sum() / (free.sum() + hidden.sum()))


def find_clusters(obs: Observation, cfg: SegmenterConfig) -> TableScene:
    """Table plane, then colour-coherent connected clusters of the points above it, each with the surface it rests
    on; clusters that are the robot go to ``TableScene.robot`` (see :func:`robot_reason`)."""
    P = obs.points_world().reshape(-1, 3)
    valid = np.isfinite(P[:, 2])
    self_hit = np.zeros(len(P), bool)
    if cfg.self_filter_margin_m is not None:
        self_hit[valid] = robot_points(P[valid], obs.gripper, cfg.self_filter_margin_m)
    valid &= ~self_hit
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
    ia = np.flatnonzero(above)  # index into Pv of each point A
    A, pix = Pv[above], idx[above]
    if len(A) == 0:
        return TableScene(plane, (), bounds, robot_pixels=np.flatnonzero(self_hit))
    rules = cfg.self_filter_margin_m is not None and cfg.robot_rules
    if rules:
        base_xy = None if obs.robot_base is None else np.asarray(obs.robot_base.position[:2], float)
        rc = robot_components(Pv, h, obs.gripper, base_xy, cfg)
        on_robot = rc.arm | rc.base
    else:
        rc, on_robot = None, np.zeros(len(Pv), bool)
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
            np.abs(vlab[a, 0] - vlab[b, 0]) < cfg.max_lightness_step
        )
        pairs = pairs[keep]
    g = (
        coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(nv, nv))
        if len(pairs)
        else coo_matrix((nv, nv))
    )
    ncomp, comp = connected_components(g, directed=False)
    sizes = np.bincount(comp, minlength=ncomp)
    hA = plane.height(A)
    comp_of_point = comp[vox_of]
    groups = [(comp_of_point == c, False) for c in np.flatnonzero(sizes >= cfg.min_cluster_voxels)]
    frag = np.flatnonzero((sizes >= cfg.min_fragment_voxels) & (sizes < cfg.min_cluster_voxels))
    if len(frag) and rules:
        # Bits of the robot (an arm seen in pieces between occluders) are never strewn stuff.
        frag = np.array([c for c in frag if on_robot[ia[comp_of_point == c]].mean() < 0.5], np.int64)
    if len(frag):
        # Scattered pieces of one colour near each other: greedy grouping, largest fragment first, by median
        # colour and distance to that fragment. Pieces of the table's own colour are depth noise, not objects:
        # the colour of the table around each piece, so that a wood grain's dark and light stripes both count.
        flab = np.array([np.median(lab[comp_of_point == c], axis=0) for c in frag])
        fxy = np.array([np.median(A[comp_of_point == c, :2], axis=0) for c in frag])
        table_xy, table_rgb = tb[:, :2], obs.rgb.reshape(-1, 3)[idx[inl]].astype(float)
        near = cKDTree(table_xy).query_ball_point(fxy, 0.02)
        table_lab_med = rgb_to_lab(np.median(table_rgb, axis=0))
        tlab = np.array(
            [rgb_to_lab(np.median(table_rgb[nb], axis=0)) if len(nb) >= 10 else table_lab_med for nb in near]
        )
        left = (colour_distance(flab, tlab) >= cfg.absorb_colour / 2) & (
            colour_distance(flab, table_lab_med) >= cfg.absorb_colour / 2
        )
        for i in np.argsort(-sizes[frag]):
            if not left[i]:
                continue
            same = (
                left
                & (colour_distance(flab, flab[i]) < cfg.absorb_colour / 2)
                & (np.linalg.norm(fxy - fxy[i], axis=1) < cfg.fragment_reach_m)
            )
            left &= ~same
            if sizes[frag[same]].sum() >= cfg.min_scatter_voxels:
                groups.append((np.isin(comp_of_point, frag[same]), True))
    group_of = np.full(len(Pv), -1)  # which group each point belongs to (for naming supports)
    for k, (sel, _) in enumerate(groups):
        group_of[ia[sel]] = k
    xy_all = Pv[:, :2]
    raw, supports = [], []
    for k, (sel, scattered) in enumerate(groups):
        pts = A[sel]
        xy = pts[:, :2]
        _, rect, _, area = min_area_rectangle(xy)
        bright = lab[sel][lab[sel][:, 0] >= np.median(lab[sel][:, 0])]  # lit faces carry the true colour
        base = float(np.percentile(hA[sel], 2))
        sup, sup_idx = support_level(xy, base, xy_all, h, (group_of == k) | on_robot, cfg, plane.residual_m)
        owners = group_of[sup_idx]
        owner = int(np.bincount(owners[owners >= 0]).argmax()) if (owners >= 0).sum() > 0.5 * len(owners) > 0 else None
        supports.append(owner)
        raw.append(
            Cluster(
                index=k,
                points_world=pts,
                pixel_index=pix[sel],
                lab=np.median(bright, axis=0),
                height_m=float(np.percentile(hA[sel], 98)),
                footprint_area_m2=area,
                rect_size_m=rect,
                base_m=base,
                scatter=scattered,
                support_m=sup,
            )
        )
    outline = table_outline(tb[:, :2]) if cfg.rim_min_length_m is not None else None
    robot, rim, kept = [], [], []
    for k, (c, (sel, _)) in enumerate(zip(raw, groups, strict=True)):
        why = (
            robot_reason(obs, c, None if rc is None else (rc.arm[ia[sel]].mean(), rc.base[ia[sel]].mean()), cfg)
            if rules
            else ""
        )
        if why:
            robot.append(replace(c, index=len(robot), robot=why))
        elif (
            outline is not None
            and c.rect_size_m[0] >= cfg.rim_min_length_m
            and on_outline(c.points_world[:, :2], outline).mean() >= 0.9
        ):
            rim.append(replace(c, index=len(rim)))
        else:
            kept.append(k)
    new_index = {k: i for i, k in enumerate(kept)}
    clusters = tuple(
        replace(raw[k], index=i, support_index=new_index.get(supports[k]) if supports[k] is not None else None)
        for i, k in enumerate(kept)
    )
    robot_pix = np.concatenate([np.flatnonzero(self_hit), *[c.pixel_index for c in robot]])
    return TableScene(plane, clusters, bounds, robot=tuple(robot), robot_pixels=robot_pix, rim=tuple(rim))


def table_outline(table_xy: np.ndarray, cell_m: float = 0.02) -> tuple[np.ndarray, tuple[float, float], float]:
    """The table top's outline: the minimum-area rectangle (centre, size, angle) of the largest connected patch of
    table-plane points (N, 2) on a grid of ``cell_m``, so that a robot's base plate or a floor patch at the table's
    height elsewhere does not count."""
    from scipy import ndimage

    key = np.floor(table_xy / cell_m).astype(np.int64)
    lo = key.min(0)
    key -= lo
    grid = np.zeros(tuple(key.max(0) + 1), bool)
    grid[key[:, 0], key[:, 1]] = True
    lab, n = ndimage.label(grid)
    if n > 1:
        grid = lab == (np.argmax(np.bincount(lab.ravel())[1:]) + 1)
    cells = (np.argwhere(grid) + lo + 0.5) * cell_m
    corners = (cells[:, None, :] + np.array([[-1, -1], [-1, 1], [1, -1], [1, 1]])[None] * cell_m / 2).reshape(-1, 2)
    c, size, theta, _ = min_area_rectangle(corners)
    return c, size, theta


def on_outline(
    xy: np.ndarray, outline: tuple[np.ndarray, tuple[float, float], float], within_m: float = 0.03
) -> np.ndarray:
    """Which points (N, 2) lie within ``within_m`` of the table outline's edges (either side) or beyond it."""
    c, (a, b), theta = outline
    cs, sn = np.cos(theta), np.sin(theta)
    L = (xy - c) @ np.array([[cs, -sn], [sn, cs]])
    inner = np.minimum(a / 2 - np.abs(L[:, 0]), b / 2 - np.abs(L[:, 1]))  # distance inside the nearest edge
    return inner < within_m


def robot_reason(obs: Observation, c: Cluster, linked: tuple[float, float] | None, cfg: SegmenterConfig) -> str:
    """Why cluster ``c`` is the robot, or "" when it may be a task object. Nothing held between the jaws at the
    proprioceptive TCP is the robot. Otherwise, ``"base"``: mostly connected (colour-blind) to the robot base's
    column; ``"arm"``: mostly connected to the hand and reaching above the palm (an arm link; an object touching
    the hand stays below it); ``"unsupported"``: its lowest point is more than ``unsupported_gap_m`` above the surface
    under it and the camera sees through the space below it (a link hanging in the air, not an object whose foot is
    hidden behind something). ``linked`` is the fraction of its points connected to the hand and to the base."""
    box = grip_box(obs.gripper)
    if _in_boxes(c.points_world, [box], 0.0).sum() >= max(5, 0.02 * len(c.points_world)):
        return ""
    if linked is not None:
        arm, base = linked
        if base >= 0.5:
            return "base"
        if arm >= 0.5 and np.percentile(c.points_world[:, 2], 98) > palm_top_z(obs.gripper):
            return "arm"
    gap = c.base_m - c.support_m
    if gap > cfg.unsupported_gap_m:
        h = c.points_world[:, 2]
        low = c.points_world[h <= max(np.percentile(h, 10), np.percentile(h, 2) + 0.005)]
        low = low[:: max(1, len(low) // 300)]
        frac = free_below(obs, low, [d for d in (0.01, 0.02) if d <= gap - 0.005])
        if frac is not None and frac >= 0.6:
            return "unsupported"
    return ""


ROPE_WORDS = ("rope", "cable", "string", "cord")


def is_rope_name(name: str) -> bool:
    """Whether an object name means a rope-like (long, thin) deformable."""
    return any(w in name.lower() for w in ROPE_WORDS)


def _bent_elongation(c: Cluster, cell_m: float = 0.005) -> float:
    """Length over width of a thin thing lying bent (a rope laid in a U or a loop, whose footprint rectangle is
    square): the area it covers (5 mm cells) over its width squared, the width being its height above the support
    (a rope's diameter). Only for a footprint it fills sparsely (under half of its rectangle): a flat mat covers
    its own, and is no rope however thin."""
    xy = np.asarray(c.points_world, float)[:, :2]
    if len(xy) < 3:
        return 0.0
    area = len(np.unique(np.floor(xy / cell_m).astype(np.int64), axis=0)) * cell_m**2
    a, b = c.rect_size_m
    if area > 0.5 * a * b:
        return 0.0
    w = max(c.height_above_support_m, cell_m)
    return float(area / w**2)


def _shape_cost(q: ObjectQuery, c: Cluster) -> float:
    """0 for a cluster that looks like the query's class, up to about 1 for one that does not."""
    name = q.name.lower()
    if q.kind == "deformable":
        grounded = float(np.clip((c.base_m - 0.01) / 0.02, 0.0, 1.0))  # lies on the table, not hangs above it
        if is_rope_name(name):  # long and thin, straight or bent
            return float(np.clip(1.0 - (max(c.elongation, _bent_elongation(c)) - 2.0) / 6.0, 0.0, 1.0)) + grounded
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
    prior = noun_prior(q.name)
    shape = q.shape or (prior.shape if prior is not None else None)
    if shape in ("cylinder", "bowl", "sphere"):
        return float(np.clip(abs(c.circularity - np.pi / 4) / 0.2, 0.0, 1.0))
    if shape in ("box", "open_box"):
        return float(np.clip((1.0 - c.circularity) / 0.2, 0.0, 1.0))
    return 0.0


@dataclass(frozen=True)
class SizePrior:
    """What a noun's object commonly measures: its shape class, its height above what it stands on and its
    footprint's long side (ranges, metres), and for a thin thing (a wall) its footprint's short side at most."""

    shape: str
    height_m: tuple[float, float]
    width_m: tuple[float, float]
    max_thickness_m: float | None = None


# Common objects with a typical size, ranges wide enough for their usual variants: a 330-500 ml drinks can is
# 66 mm across and 115-168 mm tall (food cans up to about 100 mm across); an ice-hockey puck 76 x 25 mm (a
# benchmark's toy puck is smaller, 40 mm); a mug 80 x 95 mm; a bottle 50-100 mm across, 15-35 cm tall; toy blocks
# 2-10 cm; a wall on a table a panel a few centimetres thick. Nouns that name anything from a matchbox to a crate
# ("box", "carton") or a bowl (small to serving) have no prior: their size says nothing.
NOUN_PRIORS: dict[str, SizePrior] = {
    "can": SizePrior("cylinder", (0.08, 0.20), (0.045, 0.11)),
    "tin": SizePrior("cylinder", (0.04, 0.20), (0.045, 0.12)),
    "puck": SizePrior("cylinder", (0.01, 0.05), (0.03, 0.10)),
    "cup": SizePrior("cylinder", (0.05, 0.15), (0.05, 0.13)),
    "mug": SizePrior("cylinder", (0.05, 0.15), (0.05, 0.13)),
    "glass": SizePrior("cylinder", (0.05, 0.20), (0.04, 0.12)),
    "bottle": SizePrior("cylinder", (0.10, 0.40), (0.04, 0.12)),
    "jar": SizePrior("cylinder", (0.05, 0.25), (0.04, 0.15)),
    "block": SizePrior("box", (0.01, 0.15), (0.01, 0.20)),
    "cube": SizePrior("box", (0.01, 0.15), (0.01, 0.15)),
    "brick": SizePrior("box", (0.02, 0.12), (0.05, 0.30)),
    "wall": SizePrior("box", (0.03, 0.40), (0.08, 0.60), max_thickness_m=0.06),
    "barrier": SizePrior("box", (0.03, 0.40), (0.08, 0.60), max_thickness_m=0.06),
    "ball": SizePrior("sphere", (0.02, 0.30), (0.02, 0.30)),
    "bin": SizePrior("open_box", (0.02, 0.40), (0.10, 0.80)),
    "tray": SizePrior("open_box", (0.01, 0.15), (0.10, 0.80)),
    "basket": SizePrior("open_box", (0.04, 0.40), (0.15, 0.80)),
    "crate": SizePrior("open_box", (0.08, 0.50), (0.20, 0.80)),
}


def noun_prior(name: str) -> SizePrior | None:
    """The :data:`NOUN_PRIORS` entry of the last noun in an object name that has one ("the soda can" -> can)."""
    from simpact.perception.objects import singular

    words = [singular(w) for w in name.lower().replace("-", " ").split()]
    return next((NOUN_PRIORS[w] for w in reversed(words) if w in NOUN_PRIORS), None)


def size_excess(prior: SizePrior, c: Cluster) -> float:
    """How far a cluster's size falls outside a noun's ranges: the largest factor beyond a range as a power of 2 (0
    inside every range, 1 at twice the range's bound). Heights are taken above the cluster's own support."""

    def beyond(v: float, lo: float, hi: float) -> float:
        v = max(v, 1e-4)
        return max(np.log2(max(lo, 1e-4) / v), np.log2(v / hi), 0.0)

    ex = [beyond(c.height_above_support_m, *prior.height_m), beyond(c.rect_size_m[0], *prior.width_m)]
    if prior.max_thickness_m is not None:
        ex.append(beyond(c.rect_size_m[1], 0.0, prior.max_thickness_m))
    return float(max(ex))


def similar_class(
    ref: Cluster, c: Cluster, height_ratio: float = 1.45, width_ratio: float = 1.6, circularity_step: float = 0.15
) -> bool:
    """Whether cluster ``c`` has the shape and size class of ``ref`` (height, footprint width, roundness).

    Heights and the footprint's long side survive partial occlusion by a neighbour better than areas do.
    """

    def within(a: float, b: float, r: float) -> bool:
        return max(a, b) <= r * max(min(a, b), 1e-6)

    return (
        within(c.height_m, ref.height_m, height_ratio)
        and within(c.rect_size_m[0], ref.rect_size_m[0], width_ratio)
        and abs(c.circularity - ref.circularity) <= circularity_step
    )


def assign(
    queries: Sequence[ObjectQuery],
    clusters: Sequence[Cluster],
    absorb_colour: float = 20.0,
    config: SegmenterConfig | None = None,
) -> tuple[dict[str, tuple[int, ...]], dict[str, float]]:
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
            prior = noun_prior(q.name) if q.kind == "rigid" else None
            size = 0.0 if prior is None else min(size_excess(prior, c), 1.0)
            cost[i, j] = col + 0.5 * _shape_cost(q, c) + size + size_bonus
    far = np.zeros_like(cost, bool)
    for i, q in enumerate(single):
        if q.kind != "deformable":  # a rigid object is one connected piece, never a scatter of fragments
            far[i] = [c.scatter for c in clusters]
        prior = noun_prior(q.name) if q.kind == "rigid" else None
        if prior is not None:  # "the soda can" is never a table-sized rim or a crumb
            far[i] |= np.array([size_excess(prior, c) > cfg.max_size_excess for c in clusters])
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
        members = [
            c
            for c in clusters
            if c.index not in claimed
            and not c.scatter
            and similar_class(ref, c, cfg.group_height_ratio, cfg.group_width_ratio, cfg.group_circularity_step)
        ]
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

        extra = tuple(
            c.index
            for c in clusters
            if c.index not in claimed
            and same_hue(first.lab, c.lab)
            and float(tree.query(c.points_world[:, :2])[0].min()) < 0.03
        )
        out[q.name] += extra
        claimed.update(extra)
    for q in single:
        cols = name_colours(q.name)
        if q.kind != "rigid" or len(cols) < 2 or q.name not in out:
            continue
        # A two-coloured object ("the red and blue peg") is split by the colour-coherent linking: its unclaimed
        # pieces of the name's colours that touch it (within 1.5 cm) join it, repeatedly (a striped object).
        grown = True
        while grown:
            grown = False
            tree = cKDTree(np.vstack([clusters[j].points_world for j in out[q.name]]))
            for c in clusters:
                if c.index in claimed or c.scatter:
                    continue
                if min(named_colour_distance(col, c.lab) for col in cols) > cfg.max_named_colour_distance:
                    continue
                if float(tree.query(c.points_world)[0].min()) < 0.015:
                    out[q.name] += (c.index,)
                    claimed.add(c.index)
                    grown = True
                    break
    for q in single:
        if q.kind != "deformable" or q.name not in out:
            continue
        lab0 = clusters[out[q.name][0]].lab
        # Only pieces that look like the same stuff (a rope's other part, a stray pile of beans), not an
        # upright object that happens to share the colour.
        extra = tuple(
            c.index
            for c in clusters
            if c.index not in claimed and colour_distance(lab0, c.lab) < absorb_colour and _shape_cost(q, c) <= 0.25
        )
        out[q.name] += extra
        claimed.update(extra)
    return out, costs


def container_low_pixels(
    obs: Observation, plane: Plane, container: Sequence[Cluster], cfg: SegmenterConfig, margin_m: float = 0.01
) -> np.ndarray:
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
        hue_difference_deg(lab, lab_ref) < cfg.container_low_hue_deg
    )
    return idx[same]


class TabletopSegmenter:
    """The offline default segmenter (see the module docstring). ``last_scene`` keeps the plane and clusters."""

    def __init__(self, config: SegmenterConfig | None = None):
        self.config = config or SegmenterConfig()
        self.last_scene: TableScene | None = None

    def segment(self, observation: Observation, queries: Sequence[ObjectQuery]) -> tuple[Segment, ...]:
        ts = find_clusters(observation, self.config)
        amap, costs = assign(queries, ts.clusters, self.config.absorb_colour, self.config)
        self.last_scene = replace(ts, assignment=amap, costs=costs)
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
                mask[
                    container_low_pixels(observation, ts.plane, [ts.clusters[j] for j in amap[q.name]], self.config)
                ] = True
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
    det = transformers.AutoModelForZeroShotObjectDetection.from_pretrained(
        d / "grounding-dino", local_files_only=True
    ).to(device)
    sam = predictor_mod.SAM2ImagePredictor(
        build_sam.build_sam2(str(d / "sam2.yaml"), str(d / "sam2.pt"), device=device)
    )

    def detector(rgb, prompts):
        text = ". ".join(p.lower() for p in prompts) + "."
        inputs = proc(images=rgb, text=text, return_tensors="pt").to(device)
        with torch.no_grad():
            outputs = det(**inputs)
        res = proc.post_process_grounded_object_detection(
            outputs, inputs.input_ids, threshold=0.25, text_threshold=0.25, target_sizes=[rgb.shape[:2]]
        )[0]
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
