"""Rigid reconstruction from a partial view: shape, size and pose of each rigid object.

Offline default (:func:`reconstruct_rigid`): the gravity-aligned oriented box (footprint minimum-area
rectangle + height above the table; PCA boxes are wrong on partial views), then the shape class the VLM named:
box (the box itself), cylinder / bowl (a circle fit of the footprint, which sees the back half's extent only
through the rim), sphere, or a general fallback mesh (the observed points completed down to the table and
mirrored about the vertical plane through the centre facing the camera, then its convex hull). A pose
refinement by point-to-point ICP against the observed points follows. Meshes are scaled and centred as in the
paper, ``M = alpha (M_hat - beta)``, with alpha the ratio of bounding-box diagonals taken in the OBJECT frame.
``perceive`` then hands the fit to ``completion.complete_shape``, which keeps a primitive that fits and otherwise
completes a closed mesh (the fallback hull never reaches a scene from the default reconstructor).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from scipy.spatial import cKDTree

from simpact.core import geometry as geo
from simpact.core.scene import ContainerSpec
from simpact.perception.segment import Plane, min_area_rectangle


@dataclass(frozen=True, eq=False)
class OrientedBox:
    """A gravity-aligned box: centre (world, m), full size (x, y, z) in the box frame, yaw about world z (rad)."""

    centre_m: np.ndarray
    size_m: np.ndarray
    yaw_rad: float

    @property
    def T_world_obj(self) -> np.ndarray:
        return geo.make_transform(geo.rpy_to_matrix(0.0, 0.0, self.yaw_rad), self.centre_m)

    def corners(self) -> np.ndarray:
        s = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)]) * self.size_m / 2
        return geo.transform_points(self.T_world_obj, s)


def gravity_box(points_world: np.ndarray, table_z_m: float = 0.0) -> OrientedBox:
    """Footprint minimum-area rectangle of the points' convex hull, height from the table to the top."""
    P = np.asarray(points_world, float)
    c, (a, b), yaw, _ = min_area_rectangle(P[:, :2])
    top = float(np.percentile(P[:, 2], 99.5))
    h = max(top - table_z_m, 1e-3)
    return OrientedBox(np.array([c[0], c[1], table_z_m + h / 2]), np.array([a, b, h]), yaw)


def fit_circle(xy: np.ndarray) -> tuple[np.ndarray, float]:
    """Algebraic (Kasa) circle fit to 2D points (N, 2): centre and radius. Works on partial arcs."""
    xy = np.asarray(xy, float)
    A = np.column_stack([2 * xy, np.ones(len(xy))])
    sol = np.linalg.lstsq(A, (xy**2).sum(1), rcond=None)[0]
    c = sol[:2]
    return c, float(np.sqrt(max(sol[2] + c @ c, 1e-12)))


def fit_upright_circle(
    points_world: np.ndarray, table_z_m: float, band: tuple[float, float]
) -> tuple[np.ndarray, float]:
    """Circle of an upright round object from the outer silhouette of its side points in a height band.

    In each angular sector around a first centre guess, the farthest point lies on the silhouette; a robust
    Kasa fit on those (two passes, dropping points off the circle) gives centre and radius.
    """
    P = np.asarray(points_world, float)
    h = P[:, 2] - table_z_m
    top = np.percentile(h, 99.5)
    sel = (h > band[0] * top) & (h < band[1] * top)
    xy = P[sel, :2] if sel.sum() > 20 else P[:, :2]
    c, r = fit_circle(xy)
    for _ in range(2):
        d = np.linalg.norm(xy - c, axis=1)
        ang = np.arctan2(*(xy - c).T[::-1])
        sector = np.floor((ang + np.pi) / (2 * np.pi) * 72).astype(int)
        far = np.zeros(72)
        np.maximum.at(far, sector, d)
        outer = d >= far[sector] - 0.002
        c, r = fit_circle(xy[outer])
    return c, r


def icp_point_to_point(
    source: np.ndarray,
    target: np.ndarray,
    T_init: np.ndarray | None = None,
    max_iterations: int = 50,
    tolerance_m: float = 1e-6,
    trim: float = 0.9,
    upright: bool = False,
) -> tuple[np.ndarray, float]:
    """Rigid T (4x4, no scale, no reflection) that maps ``source`` (N, 3) onto ``target`` (M, 3).

    Point-to-point ICP with a cKDTree: each iteration matches every source point to its nearest target point,
    keeps the closest ``trim`` fraction and solves Kabsch. ``upright=True`` restricts the rotation to yaw about
    z (objects standing on the table). Returns (T, rmse of the kept matches in metres).
    """
    src = np.asarray(source, float)
    tree = cKDTree(np.asarray(target, float))
    T = np.eye(4) if T_init is None else np.array(T_init, float)
    prev = np.inf
    rmse = np.inf
    for _ in range(max_iterations):
        S = geo.transform_points(T, src)
        d, j = tree.query(S)
        keep = d <= np.quantile(d, trim)
        a, b = S[keep], tree.data[j[keep]]
        ca, cb = a.mean(0), b.mean(0)
        if upright:
            A, B = a[:, :2] - ca[:2], b[:, :2] - cb[:2]
            th = np.arctan2((A[:, 0] * B[:, 1] - A[:, 1] * B[:, 0]).sum(), (A * B).sum())
            R = geo.rpy_to_matrix(0.0, 0.0, th)
        else:
            U, _, Vt = np.linalg.svd((a - ca).T @ (b - cb))
            D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])  # no reflection
            R = Vt.T @ D @ U.T
        dT = geo.make_transform(R, cb - R @ ca)
        T = dT @ T
        rmse = float(np.sqrt(np.mean(d[keep] ** 2)))
        if abs(prev - rmse) < tolerance_m:
            break
        prev = rmse
    return T, rmse


def object_frame_extents(vertices_obj: np.ndarray) -> np.ndarray:
    """Axis-aligned extents of vertices already expressed in the object's own frame."""
    V = np.asarray(vertices_obj, float)
    return V.max(0) - V.min(0)


def scale_and_centre(
    mesh_hat_vertices_obj: np.ndarray, real_size_obj_m: np.ndarray
) -> tuple[np.ndarray, float, np.ndarray]:
    """The paper's ``M = alpha (M_hat - beta)``: alpha = |real box diagonal| / |mesh box diagonal|, both in the
    object frame (a world axis-aligned box would grow with yaw); beta = the unscaled mesh's vertex centroid."""
    V = np.asarray(mesh_hat_vertices_obj, float)
    alpha = float(np.linalg.norm(real_size_obj_m) / np.linalg.norm(object_frame_extents(V)))
    beta = V.mean(0)
    return alpha * (V - beta), alpha, beta


# --- meshes -----------------------------------------------------------------------------------------------
def open_box_mesh(size_m: np.ndarray, wall_m: float = 0.006):
    """A watertight open-top box (container), centred at its bounding-box centre, as a trimesh.Trimesh."""
    import trimesh

    sx, sy, sz = np.asarray(size_m, float) / 2
    w = min(wall_m, 0.25 * min(sx, sy, sz) * 2)
    ix, iy, fz = sx - w, sy - w, -sz + w
    o = [
        (-sx, -sy, -sz),
        (sx, -sy, -sz),
        (sx, sy, -sz),
        (-sx, sy, -sz),
        (-sx, -sy, sz),
        (sx, -sy, sz),
        (sx, sy, sz),
        (-sx, sy, sz),
    ]
    i = [
        (-ix, -iy, fz),
        (ix, -iy, fz),
        (ix, iy, fz),
        (-ix, iy, fz),
        (-ix, -iy, sz),
        (ix, -iy, sz),
        (ix, iy, sz),
        (-ix, iy, sz),
    ]
    V = np.array(o + i)
    quads = [
        (0, 3, 2, 1),  # outer bottom
        (0, 1, 5, 4),
        (1, 2, 6, 5),
        (2, 3, 7, 6),
        (3, 0, 4, 7),  # outer walls
        (4, 5, 13, 12),
        (5, 6, 14, 13),
        (6, 7, 15, 14),
        (7, 4, 12, 15),  # rim
        (8, 12, 13, 9),
        (9, 13, 14, 10),
        (10, 14, 15, 11),
        (11, 15, 12, 8),  # inner walls
        (8, 9, 10, 11),
    ]  # inner floor
    F = [f for a, b, c, d in quads for f in ((a, b, c), (a, c, d))]
    m = trimesh.Trimesh(V, np.array(F), process=True)
    m.fix_normals()
    return m


def completed_hull_mesh(points_obj: np.ndarray, table_z_obj: float, view_dir_obj: np.ndarray):
    """Fallback mesh: observed points (object frame) plus their drop to the table, mirrored about the vertical
    plane through the centroid that faces the camera, then the convex hull (watertight)."""
    import trimesh

    P = np.asarray(points_obj, float)
    floor = P.copy()
    floor[:, 2] = table_z_obj
    Q = np.vstack([P, floor])
    n = np.array([view_dir_obj[0], view_dir_obj[1], 0.0])
    n /= max(np.linalg.norm(n), 1e-9)
    plane_pt = np.zeros(3)  # the gravity box's centre: the footprint is complete when the top is visible
    mirrored = Q - 2 * ((Q - plane_pt) @ n)[:, None] * n
    return trimesh.convex.convex_hull(np.vstack([Q, mirrored]))


def _box_part(extents, centre, yaw_rad: float = 0.0, pitch_rad: float = 0.0):
    import trimesh

    R = geo.rpy_to_matrix(0.0, pitch_rad, yaw_rad)
    return trimesh.creation.box(
        extents=np.asarray(extents, float), transform=geo.make_transform(R, np.asarray(centre, float))
    )


@dataclass(frozen=True, eq=False)
class ContainerFit:
    """An open container seen from above: the tray (floor + walls), and where it is open, a ramp and guide wings.

    ``T_world_obj`` sits at the tray's bounding-box centre with +x from the open side (if any) to the back wall;
    ``size_m`` is the tray's (depth along x, width along y, wall height). ``parts`` are convex trimesh boxes in the
    object frame: floor, walls, then ramp and wings. The wings' angle is their outward flare from straight out of
    the mouth (-x), degrees; length and angle are the means over the ``wings`` fitted, None / 0 without wings.
    """

    T_world_obj: np.ndarray  # (4, 4)
    size_m: np.ndarray  # (3,)
    open_side: bool
    floor_m: float
    ramp_length_m: float
    wings: int
    parts: tuple
    wall_m: float = 0.0  # the walls' thickness, measured from their tops (or the prior when they show too little)
    wing_length_m: float = 0.0
    wing_angle_deg: float | None = None

    def spec(self) -> ContainerSpec:
        """The scene's description of this container (its frame is ``T_world_obj``'s: the opening faces -x)."""
        return ContainerSpec(
            open_side="-x" if self.open_side else None,
            wall_thickness_m=self.wall_m,
            floor_height_m=self.floor_m,
            ramp_length_m=self.ramp_length_m,
            wing_count=self.wings,
            wing_length_m=self.wing_length_m,
            wing_angle_deg=self.wing_angle_deg,
        )


def wall_thickness(
    L: np.ndarray, z: np.ndarray, half: np.ndarray, h: float, walls, prior_m: float, min_points: int = 20
) -> float:
    """Thickness of thin walls from their tops seen from above: points in the tray frame ``L`` (N, 2) with heights
    ``z`` (N,), the tray's half extents, wall height ``h``, and the walls as (axis, sign) of their outward normals.

    Along each wall the tops form a band as wide as the wall; for a uniform band (p90 - p10) / 0.8 is its width,
    whatever the band's offset from the fitted outline (the inner deciles: depth noise widens the band's tails).
    The median over walls showing ``min_points`` top points, else ``prior_m``.
    """
    top = z > h - 0.004
    widths = []
    for ax, sgn in walls:
        inward = half[ax] - sgn * L[:, ax]
        band = top & (np.abs(L[:, 1 - ax]) < half[1 - ax] - 0.01) & (inward > -0.005) & (inward < 0.02)
        if band.sum() >= min_points:
            p10, p90 = np.percentile(inward[band], [10, 90])
            widths.append((p90 - p10) / 0.8)
    return float(np.clip(np.median(widths), 0.001, 0.02)) if widths else prior_m


def _line_fit(Q: np.ndarray, iterations: int = 3, band_m: float = 0.003) -> np.ndarray:
    """Unit direction (2,) of the points (N, 2) along a thin strip: PCA, twice refit on the points within ``band_m``
    (or the closer half) of the line, so that stray points at the strip's root do not tilt it."""
    keep = np.ones(len(Q), bool)
    u = np.array([1.0, 0.0])
    for _ in range(iterations):
        c = Q[keep].mean(0)
        u = np.linalg.eigh(np.cov((Q[keep] - c).T))[1][:, -1]
        r = np.abs((Q - c) @ np.array([-u[1], u[0]]))
        keep = r < max(band_m, float(np.median(r)))
    return u


def fit_container(
    points_world: np.ndarray,
    table_z_m: float,
    wall_prior_m: float = 0.004,
    high_frac: float = 0.85,
) -> ContainerFit:
    """An open-top container (a box, or a dustpan: a tray open on one side with a ramp and flared wings) from the
    points of its mask (N, 3), world metres.

    The tray is the minimum-area rectangle of the points above ``high_frac`` of the top height (wall tops; a
    dustpan's wings are lower, about half the wall height). A side is open when mask points lie beyond it: a
    ramp (low points) and wings (raised points, each a line fit) are then fitted from those points. The wall
    thickness is measured from the wall tops (:func:`wall_thickness`; ``wall_prior_m`` when they show too little).
    """
    P = np.asarray(points_world, float)
    z = P[:, 2] - table_z_m
    top = float(np.percentile(z, 99.5))
    high = z > high_frac * top
    c, (a, b), yaw, _ = min_area_rectangle(P[high, :2])
    half = np.array([a, b]) / 2
    Rz = geo.rpy_to_matrix(0.0, 0.0, yaw)[:2, :2]
    L = (P[:, :2] - c) @ Rz  # tray frame (N, 2)
    # Mask points beyond each side (within the side's span): the open side has the ramp and the wings.
    beyond = []
    for ax in (0, 1):
        for sgn in (1.0, -1.0):
            d = sgn * L[:, ax] - half[ax]
            span = np.abs(L[:, 1 - ax]) < half[1 - ax] + 0.03
            beyond.append(int(np.sum((d > 0.005) & (d < 0.1) & span)))
    k = int(np.argmax(beyond))
    open_side = beyond[k] >= 30 and beyond[k] >= 0.05 * len(P)
    if open_side:
        ax, sgn = divmod(k, 2)
        sgn = 1.0 if sgn == 0 else -1.0
        # Turn the frame so that the open side is -x.
        turn = {(0, 1.0): np.pi, (0, -1.0): 0.0, (1, 1.0): -np.pi / 2, (1, -1.0): np.pi / 2}[(ax, sgn)]
        yaw = yaw + turn
        Rz = geo.rpy_to_matrix(0.0, 0.0, yaw)[:2, :2]
        L = (P[:, :2] - c) @ Rz
        half = np.abs(np.array([[np.cos(turn), -np.sin(turn)], [np.sin(turn), np.cos(turn)]]) @ half)
    sx, sy = 2 * half
    h = float(np.median(z[z > top - 0.004]))  # the wall tops; the 99.5th percentile rides on the depth noise
    walls = [(0, 1.0), (1, 1.0), (1, -1.0)] + ([] if open_side else [(0, -1.0)])
    wall_m = wall_thickness(L, z, half, h, walls, wall_prior_m)
    inside = (np.abs(L[:, 0]) < half[0] - 1.5 * wall_m) & (np.abs(L[:, 1]) < half[1] - 1.5 * wall_m) & (z < 0.5 * h)
    # An unseen floor is taken as thick as the walls.
    floor = float(np.clip(np.median(z[inside]) if inside.sum() > 20 else wall_m, 0.002, 0.5 * h))
    parts = [
        _box_part((sx, sy, floor), (0, 0, -h / 2 + floor / 2)),
        _box_part((sx - 2 * wall_m * (not open_side), wall_m, h), (0, half[1] - wall_m / 2, 0)),
        _box_part((sx - 2 * wall_m * (not open_side), wall_m, h), (0, -half[1] + wall_m / 2, 0)),
        _box_part((wall_m, sy, h), (half[0] - wall_m / 2, 0, 0)),
    ]
    ramp_len, wing_lengths, wing_angles = 0.0, [], []
    if not open_side:
        parts.append(_box_part((wall_m, sy, h), (-half[0] + wall_m / 2, 0, 0)))
    else:
        out = -L[:, 0] - half[0]  # distance in front of the mouth
        mouth = (out > 0.002) & (out < 0.1)
        low = mouth & (np.abs(L[:, 1]) < half[1] - wall_m) & (z < floor + 0.006)
        # A ramp too low to be seen is taken at a 1:8 slope up to the floor.
        ramp_len = float(np.clip(np.percentile(out[low], 95) if low.sum() > 10 else 8 * floor, 0.01, 0.06))
        t = 0.002
        slope = float(np.arctan2(floor, ramp_len))
        # A thin plate whose top runs from the table at the ramp's foot to the floor's top at the mouth.
        parts.append(
            _box_part(
                (np.hypot(ramp_len, floor), sy, t),
                (-half[0] - ramp_len / 2, 0, -h / 2 + floor / 2 - t / 2 * np.cos(slope)),
                pitch_rad=-slope,
            )
        )  # rising towards +x
        for s in (1.0, -1.0):
            raised = mouth & (s * L[:, 1] > 0) & (z > 0.25 * h) & (z < high_frac * h)
            if raised.sum() < 15:
                continue
            Q = L[raised]
            u = _line_fit(Q)
            u = -u if u[0] > 0 else u  # pointing out of the mouth
            root = np.array([-half[0], s * (half[1] - wall_m / 2)])  # the side wall's end at the mouth
            length = float(np.percentile((Q - root) @ u, 99))
            if length < 0.02:
                continue
            wh = float(np.percentile(z[raised], 95))
            mid = root + u * length / 2
            parts.append(
                _box_part(
                    (length, wall_m, wh), (mid[0], mid[1], -h / 2 + wh / 2), yaw_rad=float(np.arctan2(u[1], u[0]))
                )
            )
            wing_lengths.append(length)
            wing_angles.append(float(np.degrees(np.arctan2(s * u[1], -u[0]))))  # outward flare from -x
    T = geo.make_transform(geo.rpy_to_matrix(0.0, 0.0, yaw), np.array([c[0], c[1], table_z_m + h / 2]))
    return ContainerFit(
        T,
        np.array([sx, sy, h]),
        open_side,
        floor,
        ramp_len,
        len(wing_lengths),
        tuple(parts),
        wall_m=wall_m,
        wing_length_m=float(np.mean(wing_lengths)) if wing_lengths else 0.0,
        wing_angle_deg=float(np.mean(wing_angles)) if wing_angles else None,
    )


# --- the reconstruction result ------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class RigidFit:
    """One reconstructed rigid object (world frame). ``mesh`` is set for shape "mesh" (object-frame vertices)."""

    shape: str  # box | cylinder | sphere | bowl | mesh
    size_m: np.ndarray  # (3,) RigidObject convention
    T_world_obj: np.ndarray  # (4, 4), gravity-aligned
    box: OrientedBox  # the observed gravity-aligned box
    icp_rmse_m: float
    mesh: object | None = None  # trimesh.Trimesh in the object frame, when shape == "mesh"
    convex_parts: tuple = ()
    alpha: float = 1.0
    note: str = ""
    container: ContainerFit | None = None  # for an open container (shape hint "open_box")


class Reconstructor(Protocol):
    def reconstruct(
        self,
        points_world: np.ndarray,
        shape_hint: str | None,
        plane: Plane,
        camera_pos_world: np.ndarray,
        rgb_crop: np.ndarray | None = None,
    ) -> RigidFit:
        """A complete shape and a pose for one object from its observed points (N, 3)."""
        ...


def _surface_samples(shape: str, size: np.ndarray, n: int = 3000, rng=None) -> np.ndarray:
    """Points on the surface of a primitive in its own frame, for ICP."""
    rng = rng or np.random.default_rng(0)
    if shape == "box":
        u = rng.uniform(-0.5, 0.5, (n, 3))
        ax = rng.integers(0, 3, n)
        u[np.arange(n), ax] = np.sign(u[np.arange(n), ax]) * 0.5
        return u * size
    r, h = size[0] / 2, size[2]
    th = rng.uniform(0, 2 * np.pi, n)
    if shape in ("cylinder", "bowl"):
        k = int(0.75 * n)
        side = np.column_stack([r * np.cos(th[:k]), r * np.sin(th[:k]), rng.uniform(-h / 2, h / 2, k)])
        rr = r * np.sqrt(rng.uniform(0, 1, n - k))
        cap = np.column_stack([rr * np.cos(th[k:]), rr * np.sin(th[k:]), np.full(n - k, h / 2)])
        return np.vstack([side, cap])
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True) * r


class PrimitiveReconstructor:
    """The offline default (see the module docstring)."""

    def __init__(self, icp: bool = True):
        self.icp = icp

    def reconstruct(self, points_world, shape_hint, plane, camera_pos_world, rgb_crop=None) -> RigidFit:
        P = np.asarray(points_world, float)
        z0 = float(np.median(plane.z_at(P[:, :2])))
        box = gravity_box(P, z0)
        shape = shape_hint or "mesh"
        note = ""
        if shape in ("cylinder", "bowl"):
            band = (0.1, 0.75) if shape == "cylinder" else (0.0, 1.01)
            c, r = fit_upright_circle(P, z0, band)
            h = box.size_m[2]
            size = np.array([2 * r, 2 * r, h])
            T = geo.make_transform(np.eye(3), np.array([c[0], c[1], z0 + h / 2]))
        elif shape == "sphere":
            A = np.column_stack([2 * P, np.ones(len(P))])
            sol = np.linalg.lstsq(A, (P**2).sum(1), rcond=None)[0]
            r = float(np.sqrt(max(sol[3] + sol[:3] @ sol[:3], 1e-12)))
            size = np.full(3, 2 * r)
            T = geo.make_transform(np.eye(3), np.array([sol[0], sol[1], z0 + r]))
        else:
            size, T = box.size_m.copy(), box.T_world_obj
        rmse = float("nan")
        if shape == "open_box":
            import trimesh

            cf = fit_container(P, z0)
            what = (
                f"open on one side: ramp {cf.ramp_length_m * 100:.1f} cm, {cf.wings} wings"
                if cf.open_side
                else "open top"
            )
            return RigidFit(
                "mesh",
                cf.size_m,
                cf.T_world_obj,
                box,
                float("nan"),
                mesh=trimesh.util.concatenate(list(cf.parts)),
                convex_parts=cf.parts,
                note=f"container (tray size; {what})",
                container=cf,
            )
        if self.icp and shape in ("box", "cylinder", "sphere"):
            model = _surface_samples(shape, size)
            # Observed points into the model frame: T_model_obs = inv(T) first, refined.
            src = P if len(P) <= 2500 else P[np.random.default_rng(0).choice(len(P), 2500, replace=False)]
            T_mo, rmse = icp_point_to_point(src, model, geo.invert_transform(T), max_iterations=15, upright=True)
            T_new = geo.invert_transform(T_mo)
            if np.linalg.norm(T_new[:3, 3] - T[:3, 3]) < 0.02:  # a refinement, not a jump to another fit
                T = T_new
                T[2, 3] = z0 + size[2] / 2  # stays resting on the table
                if shape in ("cylinder", "sphere"):
                    T[:3, :3] = np.eye(3)  # round: yaw is meaningless
            else:
                note = "ICP moved the fit by over 2 cm; kept the box fit"
        if shape in ("box", "cylinder", "sphere", "bowl"):
            return RigidFit(shape, size, T, box, rmse, note=note)
        # Fallback: completed, mirrored hull in the box frame, scaled by object-frame diagonals.
        T = box.T_world_obj
        Pobj = geo.transform_points(geo.invert_transform(T), P)
        cam_obj = geo.transform_points(geo.invert_transform(T), camera_pos_world[None])[0]
        view = -(cam_obj - Pobj.mean(0))  # from the camera into the object
        hull = completed_hull_mesh(Pobj, -box.size_m[2] / 2, view)
        V, alpha, beta = scale_and_centre(np.asarray(hull.vertices), object_frame_extents(hull.vertices))
        hull.vertices = V
        # Place the centred mesh so that its object-frame box coincides with the completed hull's.
        T = T @ geo.make_transform(np.eye(3), beta)
        return RigidFit(
            "mesh",
            object_frame_extents(V),
            T,
            box,
            rmse,
            mesh=hull,
            alpha=alpha,
            note="completed convex hull (fallback)",
        )
