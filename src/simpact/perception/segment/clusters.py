"""Clusters of points above the table and what is measured of each: the types the other modules share, the voxel
linking that keeps touching objects of different colours apart, and the table's outline."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pydantic import Field
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import ConvexHull, cKDTree

from simpact.core.types import Frozen
from simpact.perception.segment.plane import Plane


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


class SegmenterConfig(Frozen):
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
