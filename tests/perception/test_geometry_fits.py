"""Table plane, clusters, oriented boxes, ICP, alpha and particle fills against known synthetic geometry."""

import numpy as np
import pytest
from synthetic import Prim, render

from simpact.core import geometry as geo
from simpact.perception.objects import ObjectQuery
from simpact.perception.particles import fill_to_table, rope_centreline
from simpact.perception.reconstruct import (
    PrimitiveReconstructor,
    completed_hull_mesh,
    gravity_box,
    icp_point_to_point,
    open_box_mesh,
    scale_and_centre,
)
from simpact.perception.segment import FoundationSegmenter, TabletopSegmenter, fit_table_plane


def test_ransac_finds_a_known_plane_in_noisy_depth():
    """RANSAC on a tilted, offset plane with 2 mm noise and 30 % clutter recovers normal and offset."""
    rng = np.random.default_rng(1)
    n_true = np.array([0.02, -0.01, 1.0])
    n_true /= np.linalg.norm(n_true)
    xy = rng.uniform(-0.5, 0.5, (200_000, 2))
    z = (0.013 - n_true[0] * xy[:, 0] - n_true[1] * xy[:, 1]) / n_true[2] + rng.normal(0, 0.002, len(xy))
    clutter = rng.uniform([-0.5, -0.5, 0.0], [0.5, 0.5, 0.3], (60_000, 3))
    plane, inl = fit_table_plane(np.vstack([np.column_stack([xy, z]), clutter]))
    assert np.degrees(np.arccos(plane.normal @ n_true)) < 0.2
    np.testing.assert_allclose(plane.offset_m, 0.013, atol=1e-3)
    assert inl[:200_000].mean() > 0.95


def test_clustering_separates_touching_objects_of_different_colours():
    """A red box touching a brown box gives two clusters; a green distractor is not assigned."""
    obs = render(
        [
            Prim("box", (0.06, 0.1, 0.12), (0.5, 0.0), 0.0, (0.8, 0.1, 0.1)),
            Prim("box", (0.12, 0.14, 0.08), (0.5, 0.12), 0.0, (0.55, 0.35, 0.2)),
            Prim("cylinder", (0.06, 0.06, 0.15), (0.6, -0.15), 0.0, (0.2, 0.7, 0.2)),
        ]
    )
    seg = TabletopSegmenter()
    qs = [
        ObjectQuery(name="red pocky box", kind="rigid", shape="box"),
        ObjectQuery(name="brown box", kind="rigid", shape="box", role="support"),
    ]
    segs = {s.name: s for s in seg.segment(obs, qs)}
    assert len(seg.last_scene.clusters) == 3
    P = obs.points_world()
    red, brown = P[segs["red pocky box"].mask], P[segs["brown box"].mask]
    assert red[:, 1].max() < 0.053 and brown[:, 1].min() > 0.047  # split at the contact face y = 0.05
    assert not (segs["red pocky box"].mask & segs["brown box"].mask).any()


@pytest.mark.parametrize("yaw_deg", [0.0, 30.0, 65.0])
def test_gravity_box_of_a_yawed_box_recovers_size_and_yaw(yaw_deg):
    """A rendered 6x10x10 cm box: size within 5 % and yaw (mod 90 deg, sides matched) within 3 degrees."""
    obs = render([Prim("box", (0.06, 0.1, 0.1), (0.5, 0.0), np.radians(yaw_deg), (0.8, 0.1, 0.1))])
    seg = TabletopSegmenter()
    (s,) = seg.segment(obs, [ObjectQuery(name="red box", kind="rigid", shape="box")])
    box = gravity_box(obs.points_world()[s.mask], 0.0)
    np.testing.assert_allclose(box.size_m, [0.1, 0.06, 0.1], rtol=0.05)
    # size_m[0] is the long (0.1, body y) side: its direction is yaw + 90 deg, modulo 180.
    err = (np.degrees(box.yaw_rad) - (yaw_deg + 90.0) + 90.0) % 180.0 - 90.0
    assert abs(err) < 3.0


def test_icp_converges_from_a_15mm_8deg_offset():
    """Point-to-point ICP on a partial view of a box surface ends under 2 mm and 1 degree from the truth."""
    rng = np.random.default_rng(0)
    size = np.array([0.1, 0.06, 0.12])
    u = rng.uniform(-0.5, 0.5, (6000, 3))
    ax = rng.integers(0, 3, len(u))
    u[np.arange(len(u)), ax] = np.sign(u[np.arange(len(u)), ax]) * 0.5
    model = u * size
    visible = model[(model[:, 0] < 0.02) & (model[:, 2] > -0.03)]  # the camera sees one side and the top
    T_true = geo.make_transform(geo.rpy_to_matrix(0.0, 0.0, np.radians(8.0)), [0.012, -0.009, 0.0])
    observed = geo.transform_points(T_true, visible) + rng.normal(0, 0.0005, visible.shape)
    T, _ = icp_point_to_point(observed, model, np.eye(4), max_iterations=100)
    T_est = geo.invert_transform(T)  # maps the model to the observation
    assert np.linalg.norm(T_est[:3, 3] - T_true[:3, 3]) < 0.002
    ang = np.degrees(np.arccos(np.clip((np.trace(T_est[:3, :3].T @ T_true[:3, :3]) - 1) / 2, -1, 1)))
    assert ang < 1.0


def test_alpha_from_object_frame_boxes_is_yaw_invariant():
    """alpha stays the same for a box at 0, 30 and 60 degrees yaw, while a world-AABB alpha grows ~18 %."""
    import trimesh

    mesh_hat = trimesh.creation.box(extents=(2.0, 1.0, 1.5))  # the generator's unscaled output
    alphas, aabb_alphas = [], []
    for yaw in (0.0, 30.0, 60.0):
        obs = render([Prim("box", (0.12, 0.06, 0.09), (0.5, 0.0), np.radians(yaw), (0.2, 0.3, 0.8))])
        (s,) = TabletopSegmenter().segment(obs, [ObjectQuery(name="blue box", kind="rigid", shape="box")])
        P = obs.points_world()[s.mask]
        box = gravity_box(P, 0.0)
        _, a, _ = scale_and_centre(mesh_hat.vertices, np.sort(box.size_m)[::-1])
        alphas.append(a)
        aabb = np.array([np.ptp(P[:, 0]), np.ptp(P[:, 1]), P[:, 2].max()])
        aabb_alphas.append(np.linalg.norm(aabb) / np.linalg.norm(mesh_hat.extents))
    np.testing.assert_allclose(alphas, alphas[0], rtol=0.02)
    np.testing.assert_allclose(alphas[0], np.linalg.norm([0.12, 0.06, 0.09]) / np.linalg.norm([2, 1, 1.5]), rtol=0.03)
    assert aabb_alphas[1] > 1.08 * aabb_alphas[0]


def test_cylinder_fit_recovers_diameter_and_centre():
    """A rendered 7 cm x 15 cm cylinder: diameter within 5 %, centre within 3 mm."""
    obs = render([Prim("cylinder", (0.07, 0.07, 0.15), (0.55, -0.1), 0.0, (0.95, 0.5, 0.1))])
    seg = TabletopSegmenter()
    (s,) = seg.segment(obs, [ObjectQuery(name="orange bottle", kind="rigid", shape="cylinder")])
    fit = PrimitiveReconstructor().reconstruct(
        obs.points_world()[s.mask], "cylinder", seg.last_scene.plane, obs.camera.T[:3, 3]
    )
    np.testing.assert_allclose(fit.size_m, [0.07, 0.07, 0.15], rtol=0.05)
    np.testing.assert_allclose(fit.T_world_obj[:3, 3], [0.55, -0.1, 0.075], atol=0.003)


def test_fallback_and_container_meshes_are_watertight():
    """The completed, mirrored hull and the open-top box are closed surfaces of the right extent."""
    rng = np.random.default_rng(0)
    front = rng.uniform([-0.05, -0.03, -0.04], [0.05, 0.0, 0.04], (500, 3))
    hull = completed_hull_mesh(front, -0.04, np.array([0.0, 1.0, 0.0]))
    assert hull.is_watertight
    np.testing.assert_allclose(hull.extents, [0.1, 0.06, 0.08], atol=0.004)
    box = open_box_mesh(np.array([0.2, 0.15, 0.06]))
    assert box.is_watertight and box.volume > 0
    np.testing.assert_allclose(box.extents, [0.2, 0.15, 0.06], atol=1e-9)
    assert box.volume < 0.2 * 0.2 * 0.15 * 0.06 * 5  # a shell, far less than the solid box


def test_particle_fill_of_a_cylinder_has_its_volume():
    """Height-map fill of a rendered 8 cm x 5 cm cylinder: particle volume within 15 % of pi r^2 h."""
    obs = render([Prim("cylinder", (0.08, 0.08, 0.05), (0.5, 0.0), 0.0, (0.9, 0.3, 0.6))])
    (s,) = TabletopSegmenter().segment(obs, [ObjectQuery(name="pink dough", kind="deformable")])
    spacing = 0.004
    X = fill_to_table(obs.points_world()[s.mask], spacing, 0.0)
    np.testing.assert_allclose(len(X) * spacing**3, np.pi * 0.04**2 * 0.05, rtol=0.15)
    assert X[:, 2].min() > 0 and X[:, 2].max() < 0.05 + spacing


def test_rope_centreline_is_ordered_and_starts_at_the_free_end():
    """An arc-shaped rope with one end under a box: the centreline spans its length, node 0 is the other end."""
    rng = np.random.default_rng(0)
    t = rng.uniform(0, np.pi, 4000)
    r = 0.15 + rng.uniform(-0.006, 0.006, len(t))
    P = np.column_stack([0.5 + r * np.cos(t), r * np.sin(t), rng.uniform(0, 0.012, len(t))])
    box_pts = np.array([[0.65 + dx, dy, 0.05] for dx in (-0.03, 0.03) for dy in (-0.03, 0.03)])  # near t = 0
    cl = rope_centreline(P, 0.01, 0.0, others_world=box_pts)
    np.testing.assert_allclose(cl.length_m, np.pi * 0.15, rtol=0.06)
    np.testing.assert_allclose(cl.points_m[0, :2], [0.35, 0.0], atol=0.015)  # the free end, t = pi
    steps = np.linalg.norm(np.diff(cl.points_m[:, :2], axis=0), axis=1)
    assert steps.max() < 0.02  # ordered: consecutive nodes are neighbours


def test_foundation_segmenter_turns_boxes_into_depth_valid_masks():
    """A fake detector + mask model give one segment per detected query, without pixels lacking depth."""
    obs = render([Prim("box", (0.06, 0.1, 0.1), (0.5, 0.0), 0.0, (0.8, 0.1, 0.1))])

    def detector(rgb, prompts):
        return [(0, (10, 10, 100, 100), 0.9), (0, (0, 0, 5, 5), 0.3), (1, (0, 0, 1, 1), 0.1)]

    def predictor(rgb, box):
        m = np.zeros(rgb.shape[:2], bool)
        x0, y0, x1, y1 = map(int, box)
        m[y0:y1, x0:x1] = True
        return m

    segs = FoundationSegmenter(detector, predictor).segment(
        obs, [ObjectQuery(name="red box", kind="rigid"), ObjectQuery(name="cup", kind="rigid")]
    )
    assert [s.name for s in segs] == ["red box"] and segs[0].score == 0.9
    assert segs[0].mask.sum() == 90 * 90


def _dustpan_points(yaw_rad: float, centre_xy, size=(0.12, 0.15, 0.035), wing_h=0.02, rng=None) -> np.ndarray:
    """Top-view samples (N, 3) of a dustpan (floor, three walls, a 3 cm ramp on -x, two 25-degree wings), world."""
    rng = rng or np.random.default_rng(0)
    L, W, H = size
    pts = []

    def plate(x0, x1, y0, y1, z, n):
        pts.append(np.column_stack([rng.uniform(x0, x1, n), rng.uniform(y0, y1, n), np.broadcast_to(z, n)]))

    plate(-L / 2, L / 2, -W / 2, W / 2, 0.003, 3000)  # floor
    plate(L / 2 - 0.005, L / 2, -W / 2, W / 2, H, 300)  # back wall top
    for s in (1, -1):
        plate(-L / 2, L / 2, s * (W / 2 - 0.0025) - 0.0025, s * (W / 2 - 0.0025) + 0.0025, H, 300)
    x = rng.uniform(0, 0.03, 600)
    pts.append(np.column_stack([-L / 2 - x, rng.uniform(-W / 2, W / 2, 600), 0.003 * (1 - x / 0.03)]))  # ramp
    for s in (1, -1):
        t = rng.uniform(0, 0.08, 200)
        a = np.radians(25)
        pts.append(np.column_stack([-L / 2 - t * np.cos(a), s * (W / 2 + t * np.sin(a)), np.full(200, wing_h)]))
    P = np.vstack(pts)
    R = geo.rpy_to_matrix(0, 0, yaw_rad)
    P = P @ R.T
    P[:, :2] += centre_xy
    return P + rng.normal(0, 0.001, P.shape)


@pytest.mark.parametrize("yaw_deg", [0.0, 40.0, 130.0, -100.0])
def test_container_fit_finds_a_dustpans_tray_open_side_ramp_and_wings(yaw_deg):
    """The tray of a yawed dustpan comes out within 5 % in size and 1 cm in place, +x toward the back wall, with a
    ramp and both wings (25 degrees, 8 cm) in front of the open side and its 5 mm walls measured within 1.5 mm (the
    points' 1 mm noise widens the wall tops' band)."""
    from simpact.perception.reconstruct import fit_container

    P = _dustpan_points(np.radians(yaw_deg), (0.5, 0.1))
    cf = fit_container(P, 0.0)
    np.testing.assert_allclose(cf.size_m, [0.12, 0.15, 0.035], rtol=0.05)
    np.testing.assert_allclose(cf.T_world_obj[:2, 3], [0.5, 0.1], atol=0.01)
    assert cf.open_side and cf.wings == 2
    np.testing.assert_allclose(cf.ramp_length_m, 0.03, atol=0.005)
    np.testing.assert_allclose(cf.wall_m, 0.005, atol=0.0015)
    np.testing.assert_allclose(cf.wing_angle_deg, 25.0, atol=2.0)
    np.testing.assert_allclose(cf.wing_length_m, 0.08, atol=0.008)
    assert cf.spec().open_side == "-x" and cf.spec().wing_count == 2
    x_axis = cf.T_world_obj[:3, 0]
    np.testing.assert_allclose(x_axis[:2], [np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))], atol=0.03)
    assert len(cf.parts) == 7 and all(p.is_convex for p in cf.parts)


def test_container_fit_of_a_closed_box_has_four_walls_and_no_ramp():
    """Points of an open-top box with four walls give a container with no open side: floor plus four walls."""
    from simpact.perception.reconstruct import fit_container

    rng = np.random.default_rng(2)
    floor = np.column_stack([rng.uniform(-0.06, 0.06, 2000), rng.uniform(-0.05, 0.05, 2000), np.full(2000, 0.004)])
    rim = open_box_mesh(np.array([0.12, 0.1, 0.04])).vertices + [0, 0, 0.02]
    rim = rim[rim[:, 2] > 0.03]
    P = np.vstack([floor, np.repeat(rim, 50, axis=0) + rng.normal(0, 0.001, (len(rim) * 50, 3))])
    cf = fit_container(P, 0.0)
    assert not cf.open_side and len(cf.parts) == 5 and cf.ramp_length_m == 0.0
    assert cf.spec().open_side is None and cf.spec().wing_count == 0
    np.testing.assert_allclose(np.sort(cf.size_m[:2]), [0.1, 0.12], rtol=0.05)
