"""Shapes that are not primitives, completed from one view: a bottle revolved about its axis, an L-shaped bracket
as a concave height map, a cube seen as one face extruded to its depth, and primitives that fit left as they were.
Scenes are rendered with MuJoCo (mesh_scene.py) with the lab's depth noise; the true meshes are built there from
their dimensions, so the Chamfer distances and volumes below are against an independent reference."""

from __future__ import annotations

import sys
from functools import cache

import numpy as np
import pytest
from mesh_scene import BRACKET_HEIGHT_M, Placed, bottle_mesh, bracket_mesh, camera, render_objects
from synthetic import Prim, render

from simpact.core import geometry as geo
from simpact.perception.accuracy import symmetric_chamfer_m
from simpact.perception.completion import is_round, primitive_distances_m
from simpact.perception.objects import ObjectQuery
from simpact.perception.pipeline import perceive
from simpact.perception.solids import convex_pieces, fit_vertical_axis, heightfield_mesh

BOTTLE = Placed("green bottle", bottle_mesh(), (0.42, 0.1), 0.0, (0.1, 0.55, 0.2))
BRACKET = Placed("yellow bracket", bracket_mesh(), (0.5, -0.12), 0.5, (0.9, 0.75, 0.1))
CHAMFER_TOL_M = 0.008
VOLUME_TOL_REL = 0.15  # measured: +7 % (bottle), +9 % (bracket): depth noise widens what is seen


HINTS = [("cylinder", "box"), (None, None)]  # Q1's shape hints for the bottle and the bracket: wrong, or none


@cache
def _perceived(bottle_hint: str | None = "cylinder", bracket_hint: str | None = "box"):
    obs = render_objects([BOTTLE, BRACKET])
    queries = [
        ObjectQuery(name="green bottle", kind="rigid", shape=bottle_hint),
        ObjectQuery(name="yellow bracket", kind="rigid", shape=bracket_hint),
    ]
    return perceive(obs, queries=queries)


def _world_mesh(p, name):
    o = next(o for o in p.scene.objects if o.name == name)
    m = p.meshes[name].copy()
    m.apply_transform(geo.make_transform(geo.quat_to_matrix(np.array(o.pose.quat_wxyz)), np.array(o.pose.position)))
    return o, m


@pytest.mark.parametrize("hints", HINTS)
def test_a_bottle_is_completed_by_revolving_its_profile(hints):
    """Hinted a cylinder (which does not fit its neck) or not at all, the bottle is its revolved profile, within 8 mm
    Chamfer of the true bottle and 15 % of its volume, standing on the table."""
    p = _perceived(*hints)
    o, m = _world_mesh(p, "green_bottle")
    assert o.shape == "mesh" and "revolved" in p.fits["green_bottle"].note, p.fits["green_bottle"].note
    truth = BOTTLE.world_mesh()
    assert symmetric_chamfer_m(m, truth) <= CHAMFER_TOL_M
    assert abs(m.volume / truth.volume - 1) <= VOLUME_TOL_REL, (m.volume, truth.volume)
    assert abs(m.bounds[0, 2]) < 0.002, m.bounds


@pytest.mark.parametrize("hints", HINTS)
def test_an_l_shaped_bracket_becomes_a_concave_mesh(hints):
    """Hinted a box or not at all: a box would fill the bracket's inner corner, which the camera sees empty. The
    completed mesh is within 8 mm Chamfer and 15 % volume of the true L, keeps its concavity (under 80 % of its
    bounding box, the truth 57 %) and collides as several convex pieces."""
    p = _perceived(*hints)
    o, m = _world_mesh(p, "yellow_bracket")
    assert o.shape == "mesh", p.fits["yellow_bracket"].note
    truth = BRACKET.world_mesh()
    assert symmetric_chamfer_m(m, truth) <= CHAMFER_TOL_M
    assert abs(m.volume / truth.volume - 1) <= VOLUME_TOL_REL, (m.volume, truth.volume)
    assert m.volume < 0.8 * np.prod(o.size_m), (m.volume, o.size_m)
    assert abs(o.size_m[2] - BRACKET_HEIGHT_M) < 0.005
    assert len(p.parts["yellow_bracket"]) >= 2


def test_completed_meshes_rest_on_the_table_in_the_simulation_built_from_the_scene():
    """In the MuJoCo model of the perceived scene each completed object carries the VLM's mass, the bracket's centre
    of mass lies within 5 mm of the true L's (the convex pieces carry the mass where the material is, not a box's
    centre), and held still for a second nothing falls through, slides (3 mm) or tips (2 degrees)."""
    import mujoco

    from simpact.core.types import Waypoint
    from simpact.sim.mujoco import MujocoSimulator
    from simpact.sim.mujoco.builder import build_spec

    p = _perceived()
    model = build_spec(p.scene, include_gripper=False).compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    for o in p.scene.objects:
        np.testing.assert_allclose(model.body(o.name).mass[0], o.mass_kg, rtol=1e-9)
    com_true = BRACKET.world_mesh().center_mass
    assert np.linalg.norm(data.body("yellow_bracket").xipos - com_true) < 0.005
    g = p.scene.gripper
    with MujocoSimulator(p.scene) as sim:
        r = sim.rollout(sim.initial_state(), [Waypoint(pose=g.start, gripper_width_m=g.start_width_m, duration_s=1.0)])
    assert r.ok, r.failure
    for o in p.scene.objects:
        end = r.final.objects[o.name]
        assert np.linalg.norm(np.subtract(end.position_m, o.pose.position)) < 0.003, o.name
        dq = abs(float(np.dot(end.quat_wxyz, o.pose.quat_wxyz)))
        assert np.degrees(2 * np.arccos(min(dq, 1.0))) < 2.0, o.name


def test_a_cube_seen_as_one_face_is_extruded_away_from_the_camera():
    """A 4 cm cube turned square to the camera, its top another colour: its mask is one face, fitted a few mm deep;
    the cube comes back 4 cm deep (within 5 mm), its centre within 5 mm of the truth, not half a cube too near."""
    cam = camera()
    xy = np.array([0.6, 0.05])
    to_cube = xy - np.asarray(cam.T)[:2, 3]
    obs = render_objects(
        [], cubes=[("red cube", 0.04, tuple(xy), float(np.arctan2(to_cube[1], to_cube[0])), (0.8, 0.1, 0.1))]
    )
    p = perceive(obs, queries=[ObjectQuery(name="red cube", kind="rigid", shape="box")])
    o = p.scene.objects[0]
    assert "one face seen" in p.fits["red_cube"].note
    np.testing.assert_allclose(sorted(o.size_m[:2]), [0.04, 0.04], atol=0.005)
    assert np.linalg.norm(np.subtract(o.pose.position[:2], xy)) < 0.005, o.pose.position


def test_a_thin_plate_whose_top_shows_stays_thin():
    """A 4 mm plate standing square to the camera has a face's footprint too, but its top is seen with the table
    right behind it: a box extruded behind it would fill space the camera saw empty, so the plate stays thin."""
    cam = camera()
    xy = np.array([0.55, 0.0])
    to_plate = xy - np.asarray(cam.T)[:2, 3]
    yaw = float(np.arctan2(to_plate[1], to_plate[0]))
    obs = render([Prim("box", (0.004, 0.08, 0.06), tuple(xy), yaw)], camera=cam, instruction="Push the red plate.")
    p = perceive(obs, queries=[ObjectQuery(name="red plate", kind="rigid", shape="box")])
    o = p.scene.objects[0]
    assert "one face seen" not in p.fits["red_plate"].note
    assert min(o.size_m[:2]) < 0.01, o.size_m


def test_primitives_that_fit_are_kept_exactly_as_fitted():
    """A box and a can the VLM names as such, under depth noise: the completion hands back the primitive fits
    themselves (same objects, same poses), as the lab's scenes need to perceive as before."""
    import trimesh

    import simpact.perception.pipeline as pipeline

    box = trimesh.creation.box(extents=(0.08, 0.05, 0.06))
    box.apply_translation([0, 0, 0.03])
    can = trimesh.creation.cylinder(radius=0.033, height=0.12, sections=64)
    can.apply_translation([0, 0, 0.06])
    obs = render_objects(
        [
            Placed("red box", box, (0.5, -0.1), 0.4, (0.8, 0.1, 0.1)),
            Placed("blue can", can, (0.45, 0.12), 0.0, (0.1, 0.2, 0.8)),
        ]
    )
    seen: list[tuple[object, object]] = []
    real = pipeline.complete_shape

    def spy(fit, *args):
        out = real(fit, *args)
        seen.append((fit, out))
        return out

    queries = [
        ObjectQuery(name="red box", kind="rigid", shape="box"),
        ObjectQuery(name="blue can", kind="rigid", shape="cylinder"),
    ]
    mp = pytest.MonkeyPatch()
    mp.setattr(pipeline, "complete_shape", spy)
    try:
        perceive(obs, queries=queries)
    finally:
        mp.undo()
    assert len(seen) == 2 and all(a is b for a, b in seen), [b.note for _, b in seen]


def test_a_box_leaning_on_another_keeps_its_box_hint():
    """A 10 x 6 x 4 cm box tilted 20 degrees about its long axis, one edge on the table (as if leaning on another):
    its upright fit leaves points off its surface and fills space seen empty, but a box in the tilted orientation
    fits them, so the hinted box stands rather than a height map."""
    import trimesh

    import simpact.perception.pipeline as pipeline

    tilt = np.radians(20.0)
    box = trimesh.creation.box(extents=(0.10, 0.06, 0.04))
    box.apply_transform(geo.make_transform(geo.rpy_to_matrix(tilt, 0.0, 0.0), np.zeros(3)))
    box.apply_translation([0.0, 0.0, -box.bounds[0, 2]])
    obs = render_objects([Placed("red box", box, (0.5, -0.05), 0.3, (0.8, 0.1, 0.1))])
    seen: dict[str, tuple[object, object]] = {}
    real = pipeline.complete_shape

    def spy(fit, points, name, *args):
        out = real(fit, points, name, *args)
        seen[name] = (fit, out)
        return out

    mp = pytest.MonkeyPatch()
    mp.setattr(pipeline, "complete_shape", spy)
    try:
        perceive(obs, queries=[ObjectQuery(name="red box", kind="rigid", shape="box")])
    finally:
        mp.undo()
    fit, out = seen["red box"]
    assert out is fit, out.note


def test_without_coacd_a_concave_shape_collides_as_its_hull_and_says_so(monkeypatch):
    """With CoACD absent the L-shaped bracket becomes one convex hull, and the note names the extra to install."""
    monkeypatch.setitem(sys.modules, "coacd", None)  # an import of it now raises ImportError
    pieces, note = convex_pieces(bracket_mesh())
    assert len(pieces) == 1 and "simpact[geometry]" in note
    np.testing.assert_allclose(pieces[0].volume, bracket_mesh().convex_hull.volume, rtol=1e-9)


def test_distances_to_primitive_surfaces_are_the_closed_form_ones():
    """Points at known offsets outside, inside and beyond an edge of a box, a cylinder and a sphere."""
    T = geo.make_transform(geo.rpy_to_matrix(0, 0, 0.7), np.array([0.3, -0.2, 0.05]))
    local = np.array([[0.07, 0.0, 0.0], [0.03, 0.0, 0.0], [0.06, 0.04, 0.0], [0.0, 0.0, 0.0]])
    d = primitive_distances_m("box", np.array([0.1, 0.06, 0.1]), T, geo.transform_points(T, local))
    np.testing.assert_allclose(d, [0.02, 0.02, np.hypot(0.01, 0.01), 0.03], atol=1e-12)
    local = np.array([[0.05, 0.0, 0.0], [0.0, 0.01, 0.0], [0.04, 0.0, 0.07], [0.0, 0.0, 0.055]])
    d = primitive_distances_m("cylinder", np.array([0.06, 0.06, 0.1]), T, geo.transform_points(T, local))
    np.testing.assert_allclose(d, [0.02, 0.02, np.hypot(0.01, 0.02), 0.005], atol=1e-12)
    d = primitive_distances_m("sphere", np.array([0.1, 0.1, 0.1]), T, geo.transform_points(T, local))
    np.testing.assert_allclose(d, np.abs(np.linalg.norm(local, axis=1) - 0.05), atol=1e-12)


def test_round_objects_are_known_by_their_hint_or_their_noun():
    """Q1's cylinder, bowl and sphere hints, and nouns such as can, bottle, jar and mugs, are round; a box is not."""
    assert is_round("thing", "cylinder") and is_round("thing", "sphere") and is_round("thing", "bowl")
    assert is_round("red soda can", None) and is_round("wine bottle", "mesh") and is_round("two mugs", None)
    assert not is_round("yellow bracket", "box") and not is_round("candy bar", None)


def test_a_height_map_becomes_a_closed_solid_of_exactly_its_volume():
    """An L-shaped height map is a watertight solid of area x height; random maps (corners touching included) are
    watertight too."""
    H = np.full((20, 16), np.nan)
    H[:, :6] = 0.05
    H[:6, :] = 0.05
    m = heightfield_mesh(H, 0.005, np.array([0.1, -0.2]))
    assert m.is_watertight and m.is_winding_consistent
    np.testing.assert_allclose(m.volume, np.nansum(H) * 0.005**2, rtol=1e-9)
    np.testing.assert_allclose(m.bounds, [[0.1, -0.2, 0.0], [0.2, -0.12, 0.05]], atol=1e-12)
    rng = np.random.default_rng(0)
    for _ in range(20):
        R = rng.uniform(0.01, 0.05, (12, 10))
        R[rng.uniform(size=R.shape) < 0.4] = np.nan
        r = heightfield_mesh(R, 0.003, np.zeros(2))
        assert r.is_watertight and r.volume > 0


def test_the_axis_of_a_bottle_is_found_from_its_front_half():
    """Points on the front 150 degrees of the bottle's surface (its lid too) with 1 mm noise: the axis within 1 mm,
    the body's radius within 1 mm."""
    rng = np.random.default_rng(3)
    import trimesh

    m = bottle_mesh()
    S, face = trimesh.sample.sample_surface(m, 20000, seed=0)
    ang = np.degrees(np.arctan2(S[:, 1], S[:, 0]))
    front = (np.abs(ang) < 75) | (m.face_normals[face][:, 2] > 0.9)
    P = S[front] + rng.normal(0, 0.001, (int(front.sum()), 3)) + [0.4, 0.1, 0.0]
    c, r = fit_vertical_axis(P, 0.0)
    assert np.linalg.norm(c - [0.4, 0.1]) < 0.001, c
    assert abs(r - 0.034) < 0.001, r
