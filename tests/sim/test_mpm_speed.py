"""The MPM's speed paths integrate the same physics: launch layouts, the warm eigen-decomposition, sleeping,
the substep profile, the GPU path (marked ``gpu``) and the Taichi side-by-side problem."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from simpact.core.scene import DeformableObject, Material, SceneSpec
from simpact.core.types import Waypoint
from simpact.sim.mpm import MPMConfig, MPMSimulator, block_particles, dough_scene, dough_squeeze_plan
from simpact.sim.protocol import RecordOptions

NO_SHOTS = RecordOptions(screenshots=False)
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


def _cuda_available() -> bool:
    try:
        import warp as wp

        wp.init()
        return wp.get_cuda_device_count() > 0
    except Exception:
        return False


def block_scene(material: Material, size=(0.03, 0.03, 0.02), spacing=0.006, z0=0.0) -> SceneSpec:
    P = block_particles((0.5, 0.0), size, spacing, z0_m=z0, jitter=0.1, seed=0)
    d = DeformableObject(
        name="body", solver="mpm", particles_m=tuple(map(tuple, P)), radius_m=spacing / 2, material=material
    )
    return SceneSpec(deformables=(d,), gripper=dough_scene().gripper)


def hold(scene: SceneSpec, duration_s: float, n: int = 1) -> list[Waypoint]:
    g = scene.gripper
    return [Waypoint(pose=g.start, gripper_width_m=g.start_width_m, duration_s=duration_s / n) for _ in range(n)]


def squeeze(config: MPMConfig, n_waypoints: int = 3) -> np.ndarray:
    scene = dough_scene(spacing_m=0.008)
    sim = MPMSimulator(scene, config)
    r = sim.rollout(sim.initial_state(), dough_squeeze_plan()[:n_waypoints], NO_SHOTS)
    assert r.ok, r.failure
    return r.final_state.x_m


def test_the_fused_and_parallel_layouts_give_the_same_squeeze(warp):
    """One launch per frame over the touched nodes and three launches per substep agree to float32 round-off."""
    a = squeeze(MPMConfig(layout="fused", sleep_speed_m_s=None))
    b = squeeze(MPMConfig(layout="parallel", sleep_speed_m_s=None))
    np.testing.assert_allclose(a, b, atol=2e-6)


@pytest.mark.parametrize("material", [PLASTICINE, SAND], ids=["plasticine", "sand"])
@pytest.mark.parametrize("layout", ["fused", "parallel"])
def test_both_layouts_with_the_warm_eigen_path_agree_with_the_numpy_reference(warp, layout, material):
    """A block dropped 2 cm onto the table: each layout (float32, warm eigenpairs) and numpy (float64 SVD) agree
    to 20 um, as the plain Warp solver does."""
    scene = block_scene(material, z0=0.02)
    out = {}
    for name, cfg in (
        ("warp", MPMConfig(layout=layout, time_scaling="real_time", settle_s=0.0)),
        ("numpy", MPMConfig(backend="numpy", time_scaling="real_time", settle_s=0.0)),
    ):
        sim = MPMSimulator(scene, cfg)
        r = sim.rollout(sim.initial_state(), hold(scene, 0.08), NO_SHOTS)
        assert r.ok, r.failure
        out[name] = r.final_state.x_m
    np.testing.assert_allclose(out["warp"], out["numpy"], atol=2e-5)


def test_the_warm_eigenpairs_match_a_float64_svd_of_the_return_mapping(warp):
    """Projected F and Kirchhoff stress from b's warm-started eigenpairs match a float64 SVD reference (numpy's
    return mapping) to 1e-5 of the shear modulus, for random trial F a substep away from the warm start."""
    import warp as wp

    from simpact.sim.mpm import warp_solver as ws
    from simpact.sim.mpm.numpy_reference import svd_rot

    @wp.kernel
    def respond(
        F: wp.array(dtype=wp.mat33),
        Uw: wp.array(dtype=wp.mat33),
        mu: float,
        lam: float,
        ty: float,
        Fo: wp.array(dtype=wp.mat33),
        To: wp.array(dtype=wp.mat33),
    ):
        t = wp.tid()
        Fe, dg, tau, U = ws.elastic_response_warm(F[t], Uw[t], 1, mu, lam, ty, 0.0)
        Fo[t] = Fe
        To[t] = tau

    rng = np.random.default_rng(1)
    n, mu, lam, ty = 2000, 7143.0, 28571.0, 300.0
    F0 = np.eye(3) + 0.05 * rng.standard_normal((n, 3, 3))
    F1 = (np.eye(3) + 1e-3 * rng.standard_normal((n, 3, 3))) @ F0
    F1 = F1.astype(np.float32).astype(float)
    U0 = np.linalg.svd(F0)[0]
    U0[np.linalg.det(U0) < 0, :, 2] *= -1
    Fo, To = wp.zeros(n, dtype=wp.mat33), wp.zeros(n, dtype=wp.mat33)
    wp.launch(
        respond,
        dim=n,
        inputs=[
            wp.array(F1.astype(np.float32), dtype=wp.mat33),
            wp.array(U0.astype(np.float32), dtype=wp.mat33),
            mu,
            lam,
            ty,
            Fo,
            To,
        ],
    )
    U, s, V = svd_rot(F1)
    e = np.log(s)
    dev = e - e.sum(1, keepdims=True) / 3
    dn = np.linalg.norm(dev, axis=1)
    g = np.maximum(dn - np.sqrt(2 / 3) * ty / (2 * mu), 0.0)
    ne = e - g[:, None] * dev / dn[:, None]
    Fe = (U * np.exp(ne)[:, None, :]) @ np.transpose(V, (0, 2, 1))
    tau = (U * (2 * mu * ne + lam * ne.sum(1, keepdims=True))[:, None, :]) @ np.transpose(U, (0, 2, 1))
    assert np.mean(g > 0) > 0.5  # most of them yield
    np.testing.assert_allclose(Fo.numpy(), Fe, atol=1e-5)
    np.testing.assert_allclose(To.numpy() / mu, tau / mu, atol=1e-4)


def test_the_warm_eigen_path_and_the_svd_path_give_the_same_squeeze(warp):
    """The squeeze with eigenpairs refined from the last substep's lands where the SVD each substep lands."""
    a = squeeze(MPMConfig(warm_eigen=True, sleep_speed_m_s=None))
    b = squeeze(MPMConfig(warm_eigen=False, sleep_speed_m_s=None))
    np.testing.assert_allclose(a, b, atol=2e-4)


def test_a_body_at_rest_out_of_the_tools_reach_sleeps_and_barely_moves_for_it(warp):
    """With the gripper parked 12 cm above a plasticine block for 1 s, most frames are skipped once the block has
    settled, and it ends within 0.1 mm of where simulating every frame puts it."""
    scene = block_scene(PLASTICINE, size=(0.04, 0.04, 0.03))
    out = {}
    for name, speed in (("exact", None), ("sleeping", 0.005)):
        sim = MPMSimulator(scene, MPMConfig(sleep_speed_m_s=speed, time_scaling="real_time"))
        r = sim.rollout(sim.initial_state(), hold(scene, 1.0, 4), NO_SHOTS)
        assert r.ok, r.failure
        out[name] = (r.final_state.x_m, sim.last_profile)
    (xe, pe), (xs, ps) = out["exact"], out["sleeping"]
    assert pe.asleep_substeps == 0
    assert ps.asleep_substeps > ps.substeps  # most of the second slept
    assert ps.asleep_substeps + ps.substeps == pe.substeps
    np.testing.assert_allclose(xs, xe, atol=1e-4)


def test_a_tool_within_reach_keeps_the_material_awake(warp):
    """While the paddle's jaws close on the dough (from the state where they were lowered beside it), no frame
    sleeps."""
    sim = MPMSimulator(dough_scene(spacing_m=0.008), MPMConfig())
    plan = dough_squeeze_plan()
    lowered = sim.rollout(sim.initial_state(), plan[:2], NO_SHOTS).final_state
    r = sim.rollout(lowered, plan[2:3], NO_SHOTS)
    assert r.ok and sim.last_profile.asleep_substeps == 0 and sim.last_profile.substeps > 0


def test_the_rollout_profile_accounts_for_the_rollout(warp):
    """Setup, tool, solver, readback, contacts, keypoints and screenshots sum to at most the rollout's wall time,
    and the solver takes a share of it."""
    sim = MPMSimulator(dough_scene(spacing_m=0.008))
    r = sim.rollout(sim.initial_state(), dough_squeeze_plan()[:2], NO_SHOTS)
    prof = sim.last_profile
    assert set(prof.seconds) == {"setup", "tool", "solver", "readback", "contacts", "keypoints", "screenshots"}
    assert 0 < sum(prof.seconds.values()) <= r.wall_time_s + 1e-6
    assert prof.seconds["solver"] > 0


def test_the_substep_profile_times_every_stage(warp):
    """``substep_profile`` reports P2G, the grid update, G2P and their parts in milliseconds, and counts the nodes
    the particles touch (fewer than the dense grid's)."""
    from simpact.sim.mpm.numpy_reference import ToolFrame
    from simpact.sim.mpm.profile import substep_profile

    sim = MPMSimulator(dough_scene(spacing_m=0.008))
    be = sim.make_backend(sim.initial_state(), np.zeros((0, 3)))
    prof = substep_profile(be, sim.problem.dt_s, ToolFrame.empty(), n_substeps=3)
    for key in ("p2g", "grid_update", "g2p", "grid_collisions", "push_out", "constitutive", "svd"):
        assert prof[key] >= 0.0
    assert prof["p2g"] + prof["g2p"] > 0
    assert 0 < prof["active_nodes"] < prof["grid_nodes"]


@pytest.mark.gpu
@pytest.mark.skipif(not _cuda_available(), reason="needs a CUDA device that Warp sees")
def test_the_cuda_solver_agrees_with_the_cpu_solver_on_a_squeeze(warp):
    """On a GPU (the parallel layout) the squeeze lands where the CPU's fused layout puts it (float32, atomics in
    another order)."""
    a = squeeze(MPMConfig(device="cpu", sleep_speed_m_s=None))
    b = squeeze(MPMConfig(device="cuda", sleep_speed_m_s=None))
    np.testing.assert_allclose(a, b, atol=5e-5)


@pytest.mark.gpu
@pytest.mark.skipif(not _cuda_available(), reason="needs a CUDA device that Warp sees")
def test_the_cuda_solver_agrees_with_the_numpy_reference_on_a_drop(warp):
    """A plasticine block dropped onto the table on the GPU agrees with the float64 numpy reference to 20 um."""
    scene = block_scene(PLASTICINE, z0=0.02)
    out = {}
    for name, cfg in (
        ("cuda", MPMConfig(device="cuda", time_scaling="real_time", settle_s=0.0)),
        ("numpy", MPMConfig(backend="numpy", time_scaling="real_time", settle_s=0.0)),
    ):
        sim = MPMSimulator(scene, cfg)
        assert name != "cuda" or sim.device.startswith("cuda")
        r = sim.rollout(sim.initial_state(), hold(scene, 0.08), NO_SHOTS)
        out[name] = r.final_state.x_m
    np.testing.assert_allclose(out["cuda"], out["numpy"], atol=2e-5)


def test_the_taichi_squeeze_solves_the_same_problem(warp):
    """The benchmark's Taichi MLS-MPM, replaying simpact's tool frames on the same grid with the SVD path, ends
    within 10 um of simpact's particles (skipped without ``simpact[taichi]``)."""
    pytest.importorskip("taichi", reason="the side-by-side benchmark needs the simpact[taichi] extra")
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
    from deformables_mpm import _RecordingSimulator, _with_static
    from taichi_mpm import run_taichi_squeeze

    scene = dough_scene(spacing_m=0.008)
    sim = _RecordingSimulator(scene, MPMConfig(sleep_speed_m_s=None, warm_eigen=False))
    r = sim.rollout(sim.initial_state(), dough_squeeze_plan()[:3], NO_SHOTS)
    frames = [(n, dt, _with_static(sim.recorder.be.static, f)) for n, dt, f in sim.recorder.frames]
    out = run_taichi_squeeze(sim.problem, sim.recorder.be.g, frames, threads=1)
    np.testing.assert_allclose(out["x_m"], r.final_state.x_m, atol=1e-5)


@pytest.mark.skipif(_cuda_available(), reason="checks the message on a machine without CUDA")
def test_asking_for_cuda_without_a_gpu_names_the_fix(warp):
    """device='cuda' on a machine where Warp sees no GPU raises a ConfigError that names 'cpu' and 'auto'."""
    from simpact.errors import ConfigError

    with pytest.raises(ConfigError, match="device='cpu' or 'auto'"):
        MPMSimulator(dough_scene(spacing_m=0.008), MPMConfig(device="cuda"))
