"""MLS-MPM simulator: conservation laws, material behaviour, boundaries, protocol and the numpy reference."""

from __future__ import annotations

import json
import math
import pickle
import subprocess
import sys

import numpy as np
import pytest

from simpact.core.scene import DeformableObject, Material, SceneSpec
from simpact.core.types import Waypoint
from simpact.sim.measures.particles import dough_side_ratio
from simpact.sim.mpm import MPMConfig, MPMSimulator, block_particles, dough_scene, dough_squeeze_plan
from simpact.sim.mpm.numpy_reference import ToolFrame
from simpact.sim.protocol import RecordOptions

NO_SHOTS = RecordOptions(screenshots=False)
JELLY = Material(model="jelly", youngs_modulus_pa=2.0e4, poisson_ratio=0.3, density_kg_m3=1000.0, friction=0.6)
PLASTICINE = Material(
    model="plasticine",
    youngs_modulus_pa=2.0e5,
    poisson_ratio=0.3,
    density_kg_m3=1400.0,
    yield_stress_pa=2.0e3,
    friction=0.6,
)
SAND = Material(
    model="sand",
    youngs_modulus_pa=2.0e4,
    poisson_ratio=0.3,
    density_kg_m3=1500.0,
    friction_angle_deg=30.0,
    friction=1.0,
)


@pytest.fixture(scope="module")
def warp():
    return pytest.importorskip("warp", reason="the Warp MPM solver needs the simpact[mpm] extra (warp-lang)")


def block_scene(material: Material, size=(0.04, 0.04, 0.04), spacing=0.006, z0=0.0, seed=0, tool="paddle") -> SceneSpec:
    P = block_particles((0.5, 0.0), size, spacing, z0_m=z0, jitter=0.1, seed=seed)
    d = DeformableObject(
        name="body", solver="mpm", particles_m=tuple(map(tuple, P)), radius_m=spacing / 2, material=material
    )
    base = dough_scene()
    return SceneSpec(deformables=(d,), gripper=base.gripper.model_copy(update={"tool": tool}))


def hold(scene: SceneSpec, duration_s: float, n: int = 1) -> list[Waypoint]:
    """Waypoints that keep the gripper at its start pose (the body evolves on its own)."""
    g = scene.gripper
    return [Waypoint(pose=g.start, gripper_width_m=g.start_width_m, duration_s=duration_s / n) for _ in range(n)]


def random_motion_backend(backend: str, seed: int = 0):
    """A jelly block with a random velocity field, far from every boundary, with gravity and the table off."""
    scene = block_scene(JELLY, size=(0.03, 0.03, 0.03), z0=0.05)
    sim = MPMSimulator(scene, MPMConfig(backend=backend, gravity=False, table=False))
    s = sim.initial_state()
    rng = np.random.default_rng(seed)
    v = rng.normal(0, 0.05, s.x_m.shape)
    be = sim.make_backend(s, np.zeros((0, 3)))
    be.set_state(s.x_m, v, s.C, s.F, s.plastic)
    return sim, be, v


@pytest.mark.parametrize("backend", ["numpy", "warp"])
def test_p2g_transfers_exactly_the_particle_mass_to_the_grid(backend, request):
    """Sum of grid masses after P2G equals the sum of particle masses (float tolerance)."""
    if backend == "warp":
        request.getfixturevalue("warp")
    sim, be, _ = random_motion_backend(backend)
    grid_m = be.grid_mass_after_p2g(sim.problem.dt_s)
    rtol = 1e-12 if backend == "numpy" else 1e-5  # float64 vs float32 sums
    np.testing.assert_allclose(grid_m.sum(), sim.problem.mass_kg.sum(), rtol=rtol)


@pytest.mark.parametrize("backend", ["numpy", "warp"])
def test_linear_momentum_is_conserved_without_boundaries_or_gravity(backend, request):
    """APIC/MLS transfers with internal stress only conserve total momentum over 40 substeps."""
    if backend == "warp":
        request.getfixturevalue("warp")
    sim, be, v0 = random_motion_backend(backend)
    m = sim.problem.mass_kg
    p0 = (m[:, None] * v0).sum(axis=0)
    be.run(40, sim.problem.dt_s, ToolFrame.empty())
    p1 = (m[:, None] * be.get_state()["v"]).sum(axis=0)
    scale = (m[:, None] * np.abs(v0)).sum()  # momentum magnitude scale of the random field
    atol = (1e-9 if backend == "numpy" else 2e-5) * scale
    np.testing.assert_allclose(p1, p0, atol=atol)


def squeeze_extent(material: Material) -> tuple[float, float, float]:
    """x extent before, at the end of the squeeze to 4.5 cm, and after release and lift, of a 7 cm block."""
    scene = block_scene(material, size=(0.07, 0.04, 0.03))
    sim = MPMSimulator(scene, MPMConfig(settle_s=0.3))
    plan = dough_squeeze_plan(target_width_m=0.045)[:5]
    r = sim.rollout(sim.initial_state(), plan, NO_SHOTS)
    assert r.ok, r.failure
    ext = [s.objects["body"].bbox_max_m[0] - s.objects["body"].bbox_min_m[0] for s in r.snapshots]
    x0 = r.initial.objects["body"]
    return float(x0.bbox_max_m[0] - x0.bbox_min_m[0]), ext[2], ext[-1]


def test_an_elastic_jelly_block_returns_to_its_shape_after_a_squeeze(warp):
    """Jelly squeezed to 65 % of its length recovers to within 10 % of its original length."""
    before, squeezed, after = squeeze_extent(JELLY)
    assert squeezed < 0.8 * before
    np.testing.assert_allclose(after, before, rtol=0.10)


def test_a_plasticine_block_keeps_its_squeezed_shape(warp):
    """Plasticine squeezed from 7 cm to 4.5 cm stays below 5.5 cm after release: the side ratio changes and stays."""
    before, squeezed, after = squeeze_extent(PLASTICINE)
    assert squeezed < 0.05
    assert after < 0.055, f"after release the block is {after:.3f} m long (was {before:.3f} m)"


def flank_angle_deg(x: np.ndarray, ring_m: float = 0.008) -> tuple[float, float]:
    """(flank slope in degrees, pile height in m) of a heap: the 95th-percentile height in rings of
    ``ring_m`` (one grid cell) around the heap's axis, fitted by a line between 20 % and 80 % of the height."""
    rad = np.linalg.norm(x[:, :2] - x[:, :2].mean(axis=0), axis=1)
    edges = np.arange(0.0, rad.max() + ring_m, ring_m)
    mid, top = [], []
    for a, b in zip(edges[:-1], edges[1:]):
        z = x[(rad >= a) & (rad < b), 2]
        if len(z) > 3:
            mid.append(0.5 * (a + b))
            top.append(np.percentile(z, 95))
    mid, top = np.array(mid), np.array(top)
    h = top.max()
    flank = (top > 0.2 * h) & (top < 0.8 * h)
    return math.degrees(math.atan(-np.polyfit(mid[flank], top[flank], 1)[0])), float(h)


def test_a_sand_column_settles_to_an_angle_of_repose_near_its_friction_angle(warp):
    """A 6 x 6 x 3 cm Drucker-Prager column (friction angle 30 deg) slumps to flanks of 30 +- 10 deg, stays on
    the table and inside the grid's walls.

    The column is about as tall as it is wide (aspect ~1): its flanks slump and its top stays, so the flank
    slope is the repose angle. Taller columns run out dynamically and leave lower slopes in real sand too
    (Lube et al. 2004). Measured 20-21 deg here, the same at 4, 3 and 2 mm spacing, at cfl 0.2 and with a
    stickier table (Drucker-Prager flow in a collapse ends below the static repose angle); the tolerance is
    the +-10 deg the issue asks for. Before the table acted on the z = 0 node layer it was 0-10 deg.
    """
    scene = block_scene(SAND, size=(0.06, 0.06, 0.03), spacing=0.004)
    sim = MPMSimulator(scene, MPMConfig(time_scaling="real_time", settle_s=0.0))
    r = sim.rollout(sim.initial_state(), hold(scene, 0.6, 3), NO_SHOTS)
    assert r.ok, r.failure
    x = r.final_state.x_m
    for s in r.snapshots:
        assert s.objects["body"].bbox_min_m[2] >= -sim.problem.spacing_m
    grid = sim.make_backend(sim.initial_state(), np.zeros((0, 3))).g
    wall_lo = grid.origin_m[:2] + 2 * grid.dx_m
    wall_hi = grid.upper_m[:2] - 2 * grid.dx_m
    assert np.all(x[:, :2].min(axis=0) > wall_lo + grid.dx_m) and np.all(x[:, :2].max(axis=0) < wall_hi - grid.dx_m)
    angle, h = flank_angle_deg(x)
    print(f"angle of repose {angle:.1f} deg, pile height {h:.3f} m")
    assert h < 0.028  # it did slump (the column was 3 cm)
    assert abs(angle - 30.0) <= 10.0, f"angle of repose {angle:.1f} deg"


def test_rollouts_are_deterministic_and_states_pickle(warp):
    """Two rollouts from the same state give bit-identical particles; the state survives pickling."""
    scene = block_scene(PLASTICINE, size=(0.04, 0.04, 0.03), z0=0.01)
    sim = MPMSimulator(scene)
    s0 = pickle.loads(pickle.dumps(sim.initial_state()))
    a = sim.rollout(s0, hold(scene, 0.2, 2), NO_SHOTS)
    b = sim.rollout(s0, hold(scene, 0.2, 2), NO_SHOTS)
    np.testing.assert_array_equal(a.final_state.x_m, b.final_state.x_m)
    c = sim.rollout(pickle.loads(pickle.dumps(a.final_state)), hold(scene, 0.1), NO_SHOTS)
    assert c.ok and c.final_state.time_s > a.final_state.time_s


@pytest.mark.parametrize("material", [PLASTICINE, SAND], ids=["plasticine", "sand"])
def test_warp_agrees_with_the_numpy_reference_on_a_short_drop(warp, material):
    """A plasticine or sand block dropped 2 cm onto the table: Warp (float32) and numpy (float64) agree to 20 um."""
    scene = block_scene(material, size=(0.03, 0.03, 0.02), z0=0.02)
    out = {}
    for backend in ("warp", "numpy"):
        sim = MPMSimulator(scene, MPMConfig(backend=backend, time_scaling="real_time", settle_s=0.0))
        r = sim.rollout(sim.initial_state(), hold(scene, 0.08), NO_SHOTS)
        assert r.ok, r.failure
        out[backend] = r.final_state.x_m
    moved = np.abs(out["numpy"] - scene.deformables[0].points).max()
    assert moved > 0.005  # it really fell
    np.testing.assert_allclose(out["warp"], out["numpy"], atol=2e-5)


def test_snapshots_follow_the_rollout_context_format(warp):
    """One snapshot per waypoint, each with keypoints and a bbox that serialize to JSON."""
    scene = dough_scene(spacing_m=0.008)
    sim = MPMSimulator(scene)
    plan = dough_squeeze_plan()[:3]
    r = sim.rollout(sim.initial_state(), plan, NO_SHOTS)
    assert r.ok and len(r.snapshots) == len(plan)
    assert [s.waypoint_index for s in r.snapshots] == list(range(len(plan)))
    ctx = r.snapshots[-1].to_context()
    json.dumps(ctx)
    d = ctx["objects"]["dough"]
    assert set(d) == {"position", "keypoints", "bbox"} and len(d["keypoints"]) > 0
    np.testing.assert_allclose(r.snapshots[-1].gripper_position_m, plan[-1].pose.p, atol=1e-9)
    assert r.snapshots[-1].gripper_width_m == pytest.approx(plan[-1].gripper_width_m)
    assert dough_side_ratio(r.snapshots[-1].objects["dough"].particles_m)["ratio"] >= 1.0


def test_a_time_step_far_above_the_cfl_limit_fails_the_rollout_without_raising(warp):
    """dt = 40x the CFL step diverges; the rollout reports ok=False with a reason and the last good state."""
    scene = block_scene(JELLY, size=(0.03, 0.03, 0.03), z0=0.02)
    cfl = MPMSimulator(scene).problem.dt_cfl_s
    sim = MPMSimulator(scene, MPMConfig(dt_s=40 * cfl, time_scaling="real_time"))
    s0 = sim.initial_state()
    r = sim.rollout(s0, hold(scene, 0.5, 5), NO_SHOTS)
    assert not r.ok
    assert "diverged" in r.failure
    assert np.all(np.isfinite(r.final_state.x_m))
    assert len(r.snapshots) < 5


def test_importing_the_package_does_not_import_warp_and_the_error_names_the_extra():
    """``import simpact.sim.mpm`` leaves Warp unloaded; without Warp the simulator says pip install 'simpact[mpm]'."""
    code = (
        "import sys\n"
        "class Block:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name == 'warp' or name.startswith('warp.'):\n"
        "            raise ImportError('blocked')\n"
        "sys.meta_path.insert(0, Block())\n"
        "import simpact.sim.mpm as m\n"
        "assert 'warp' not in sys.modules\n"
        "try:\n"
        "    m.MPMSimulator(m.dough_scene(spacing_m=0.01))\n"
        "except ImportError as e:\n"
        "    print(e)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert "pip install 'simpact[mpm]'" in out


def test_sweeping_scene_treats_a_low_box_as_an_open_container():
    """A tray (height <= half its width) becomes a floor and four walls; a tall box stays solid."""
    from simpact.sim.mpm import sweeping_scene
    from simpact.sim.mpm.problem import build_problem

    p = build_problem(sweeping_scene(), MPMConfig())
    assert len(p.static_boxes) == 5


def test_a_mesh_with_convex_parts_becomes_one_box_collider_per_part(tmp_path):
    """Each convex part of a mesh object is its own static box collider at its place in the world, so an open
    container stays open for the particles (not one solid box)."""
    import trimesh

    from simpact.core.scene import RigidObject
    from simpact.core.types import Pose
    from simpact.sim.mpm.problem import static_boxes

    (tmp_path / "meshes").mkdir()
    floor = trimesh.creation.box(extents=(0.1, 0.08, 0.004), transform=geo_translate((0, 0, -0.018)))
    wall = trimesh.creation.box(extents=(0.005, 0.08, 0.04), transform=geo_translate((0.0475, 0, 0)))
    for i, m in enumerate((floor, wall)):
        m.export(tmp_path / "meshes" / f"pan_part{i}.obj")
    trimesh.util.concatenate([floor, wall]).export(tmp_path / "meshes" / "pan.obj")
    yaw = np.radians(30)
    pan = RigidObject(
        name="pan",
        shape="mesh",
        size_m=(0.1, 0.08, 0.04),
        mesh_file="meshes/pan.obj",
        convex_parts=("meshes/pan_part0.obj", "meshes/pan_part1.obj"),
        fixed=True,
        pose=Pose(position=(0.5, 0.0, 0.02), quat_wxyz=(np.cos(yaw / 2), 0, 0, np.sin(yaw / 2))),
    )
    scene = SceneSpec(objects=(pan,), base_dir=str(tmp_path))
    boxes = static_boxes(scene, MPMConfig(), 0.5)
    assert len(boxes) == 2
    np.testing.assert_allclose(sorted(boxes[0].half_extents_m * 2), [0.004, 0.08, 0.1], atol=1e-6)
    np.testing.assert_allclose(boxes[0].center_m, [0.5, 0.0, 0.002], atol=1e-6)
    wall_c = np.array([0.5 + 0.0475 * np.cos(yaw), 0.0475 * np.sin(yaw), 0.02])
    np.testing.assert_allclose(boxes[1].center_m, wall_c, atol=1e-6)


def geo_translate(t):
    T = np.eye(4)
    T[:3, 3] = t
    return T


def test_contacts_report_the_paddle_on_the_dough_and_not_a_box_it_never_reaches(warp):
    """Squeezing the dough: dough|gripper and dough|table touch; a box 20 cm away touches neither."""
    from simpact.core.scene import RigidObject
    from simpact.core.types import Pose

    base = dough_scene(spacing_m=0.008)
    far = RigidObject(
        name="far_box", shape="box", size_m=(0.04, 0.04, 0.04), fixed=True, pose=Pose(position=(0.5, 0.2, 0.02))
    )
    scene = base.model_copy(update={"objects": (far,)})
    sim = MPMSimulator(scene)
    pairs = (("gripper", "dough"), ("dough", "table"), ("dough", "far_box"), ("gripper", "far_box"))
    r = sim.rollout(
        sim.initial_state(), dough_squeeze_plan()[:3], RecordOptions(screenshots=False, contact_pairs=pairs)
    )
    assert r.ok, r.failure
    assert r.contacts == {"gripper|dough": True, "dough|table": True, "dough|far_box": False, "gripper|far_box": False}
    none = sim.rollout(
        sim.initial_state(), dough_squeeze_plan()[:1], RecordOptions(screenshots=False, contact_pairs=pairs)
    )
    assert none.contacts["gripper|dough"] is False  # above the dough: no contact yet


def test_starting_warp_prints_nothing_on_stdout_so_json_output_stays_one_object(warp):
    """Warp's banner and module-load lines would precede a command's `--json` object on stdout."""
    code = (
        "from simpact.sim.mpm import MPMConfig, MPMSimulator, dough_scene, dough_squeeze_plan\n"
        "from simpact.sim.protocol import RecordOptions\n"
        "sim = MPMSimulator(dough_scene(spacing_m=0.01))\n"
        "sim.rollout(sim.initial_state(), dough_squeeze_plan()[:1], RecordOptions(screenshots=False))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout == ""
