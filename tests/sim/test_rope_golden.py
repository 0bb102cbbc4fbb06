"""Short rope rollouts, one per branch of the step (grasp and release, jaws, obstacles, table friction, a block
resting on the rope, the dense-gain and the banded global step), reproduce a stored golden result.

The golden file holds each rollout's final state and an arithmetic probe of the machine that wrote it. Where the
probe matches, the rollouts must be bit-identical (a refactor of the solver must not move a single bit: the
hand-answered replays hash prompts that carry rope poses). Elsewhere another BLAS kernel rounds differently, so
they must agree within 1e-9 m (these scenes keep away from the grasp and stick thresholds, where last-bit
differences grow). Regenerate, after a deliberate change of the rope's physics only:

    .venv/bin/python tests/sim/test_rope_golden.py
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import scipy
from scipy.linalg import lapack

import simpact.sim.rope.model as model_mod
from simpact.core.scene import DOWNWARD_QUAT_WXYZ, DeformableObject, GripperSpec, Material, RigidObject, SceneSpec
from simpact.core.types import Pose, Waypoint
from simpact.sim.protocol import RecordOptions, Rollout
from simpact.sim.rope import RopeConfig, RopeSimulator

GOLDEN = Path(__file__).resolve().parents[1] / "fixtures" / "rope_golden.npz"
R = 0.005
RECORD = RecordOptions(screenshots=False, contact_pairs=(("rope", "table"), ("rope", "gripper")))
FIELDS = ("x_m", "v_m_s", "attached", "offsets_tcp_m", "table_force_n", "stuck")


def _rope(x0: float, length: float, n: int, z: float = R) -> DeformableObject:
    pts = np.stack([np.linspace(x0, x0 + length, n), np.zeros(n), np.full(n, z)], axis=1)
    mat = Material(model="rope", youngs_modulus_pa=1e6, density_kg_m3=1100.0, friction=0.6)
    return DeformableObject(name="rope", solver="pd", particles_m=tuple(map(tuple, pts)), radius_m=R, material=mat)


def _at(p, width: float, duration_s: float) -> Waypoint:
    pose = Pose(position=tuple(float(v) for v in p), quat_wxyz=DOWNWARD_QUAT_WXYZ)
    return Waypoint(pose=pose, gripper_width_m=width, duration_s=duration_s)


def _gripper(p, width: float = 0.1) -> GripperSpec:
    return GripperSpec(
        start=Pose(position=tuple(float(v) for v in p), quat_wxyz=DOWNWARD_QUAT_WXYZ), start_width_m=width
    )


def _block(x_m: float, mass_kg: float = 2.0) -> RigidObject:
    return RigidObject(
        name="clamp",
        shape="box",
        size_m=(0.055, 0.08, 0.045),
        pose=Pose(position=(x_m, 0.0, 0.0225)),
        mass_kg=mass_kg,
        friction=0.8,
    )


def _grasp_drag_release() -> tuple[SceneSpec, list[Waypoint]]:
    """The end grasped, dragged beside a box that overlaps the rope by a millimetre, and let go."""
    end = np.array([0.7, 0.0, R])
    box = RigidObject(name="block", shape="box", size_m=(0.04, 0.04, 0.04), pose=Pose(position=(0.5, 0.024, 0.02)))
    scene = SceneSpec(deformables=(_rope(0.3, 0.4, 40),), objects=(box,), gripper=_gripper(end + [0, 0, 0.01]))
    drag = end + [-0.03, -0.05, 0.03]
    plan = [_at(end + [0, 0, 0.01], 0.0, 0.12), _at(drag, 0.0, 0.3), _at(drag, 0.1, 0.1)]
    return scene, plan


def _clamped_drag() -> tuple[SceneSpec, list[Waypoint]]:
    """The free end dragged away from a block resting on the other end."""
    end = np.array([0.6, 0.0, R])
    scene = SceneSpec(deformables=(_rope(0.3, 0.3, 30),), objects=(_block(0.3),), gripper=_gripper(end + [0, 0, 0.01]))
    return scene, [_at(end + [0, 0, 0.01], 0.0, 0.12), _at(end + [-0.1, 0.08, 0.03], 0.0, 0.35)]


def _long_rope_clamped() -> tuple[SceneSpec, list[Waypoint]]:
    """A rope of more particles than the dense gain serves, its free end dragged from a block on the other end."""
    end = np.array([0.6, 0.0, R])
    scene = SceneSpec(deformables=(_rope(0.3, 0.3, 181),), objects=(_block(0.3),), gripper=_gripper(end + [0, 0, 0.01]))
    return scene, [_at(end + [0, 0, 0.01], 0.0, 0.12), _at(end + [-0.05, 0.04, 0.02], 0.0, 0.2)]


def _jaws_sweep_the_clamp() -> tuple[SceneSpec, list[Waypoint]]:
    """Open jaws at table level sweep sideways through a lightly clamped rope end."""
    start = np.array([0.4, -0.03, 0.012])
    scene = SceneSpec(deformables=(_rope(0.3, 0.3, 30),), objects=(_block(0.3, 0.05),), gripper=_gripper(start, 0.02))
    return scene, [_at(start + [0.0, 0.05, 0.0], 0.02, 0.4)]


def _u_on_a_slippery_table() -> tuple[SceneSpec, list[Waypoint]]:
    """A soft rope released in a bend slides against table friction, the gripper away."""
    s = np.linspace(0.0, np.pi, 33)
    pts = np.stack([0.45 - 0.08 * np.sin(s), 0.08 * np.cos(s), np.full(len(s), R)], axis=1)
    mat = Material(model="rope", youngs_modulus_pa=1e5, density_kg_m3=1100.0, friction=0.05)
    rope = DeformableObject(name="rope", solver="pd", particles_m=tuple(map(tuple, pts)), radius_m=R, material=mat)
    away = np.array([0.6, 0.35, 0.3])
    return SceneSpec(deformables=(rope,), gripper=_gripper(away)), [_at(away, 0.1, 0.3)]


def _falling_onto_the_table() -> tuple[SceneSpec, list[Waypoint]]:
    """A rope dropped from 3 cm falls free, then lands and slides to rest."""
    away = np.array([0.6, 0.35, 0.3])
    return SceneSpec(deformables=(_rope(0.3, 0.4, 40, z=0.03),), gripper=_gripper(away)), [_at(away, 0.1, 0.2)]


SCENES: dict[str, Callable[[], tuple[SceneSpec, list[Waypoint]]]] = {
    "grasp_drag_release": _grasp_drag_release,
    "clamped_drag": _clamped_drag,
    "long_rope_clamped": _long_rope_clamped,
    "jaws_sweep_the_clamp": _jaws_sweep_the_clamp,
    "u_on_a_slippery_table": _u_on_a_slippery_table,
    "falling_onto_the_table": _falling_onto_the_table,
}
CONFIG = RopeConfig(settle_s=0.05)


def _rollout(scene_name: str, banded: bool) -> Rollout:
    old = model_mod.DENSE_GAIN_MAX_PARTICLES
    model_mod.DENSE_GAIN_MAX_PARTICLES = 0 if banded else old
    try:
        scene, plan = SCENES[scene_name]()
        sim = RopeSimulator(scene, CONFIG)
        assert (sim._stepper.free_solver.gain is None) == (banded or sim.model.n > old)
        return sim.rollout(sim.initial_state(), plan, RECORD)
    finally:
        model_mod.DENSE_GAIN_MAX_PARTICLES = old


def arithmetic_probe() -> str:
    """A hash of the kernels a rope step leans on (a GEMM, a banded Cholesky solve, einsum) on fixed inputs."""
    rng = np.random.default_rng(0)
    a, b = rng.standard_normal((40, 79)), rng.standard_normal((79, 3))
    ab = np.vstack([np.full(40, 9.0), rng.uniform(-1, 1, 40), rng.uniform(-1, 1, 40)])
    c, _ = lapack.dpbtrf(ab, lower=1)
    x, _ = lapack.dpbtrs(c, b[:40], lower=1)
    parts = [a @ b, x, np.einsum("ij,ij->i", b, b)]
    tag = f"numpy {np.__version__} scipy {scipy.__version__}".encode()
    return hashlib.sha256(tag + b"".join(p.tobytes() for p in parts)).hexdigest()


def results() -> dict[str, np.ndarray]:
    """Every golden rollout's final state, flattened into named arrays."""
    out: dict[str, np.ndarray] = {}
    for name in SCENES:
        for banded in (False, True):
            ro = _rollout(name, banded)
            key = f"{name}{'_banded' if banded else ''}"
            for f in FIELDS:
                out[f"{key}/{f}"] = getattr(ro.final_state, f)
            out[f"{key}/contacts"] = np.array(json.dumps(ro.contacts, sort_keys=True))
            out[f"{key}/ok"] = np.array(ro.ok)
    return out


@pytest.fixture(scope="module")
def golden() -> dict[str, np.ndarray]:
    with np.load(GOLDEN) as z:
        return {k: z[k] for k in z.files}


@pytest.fixture(scope="module")
def now() -> dict[str, np.ndarray]:
    return results()


def test_the_golden_scenes_reach_every_branch_of_the_step(now):
    """The scenes grasp and release, push off the jaws and a box, slide under friction and hold under a block."""
    assert now["grasp_drag_release/contacts"] == json.dumps({"rope|gripper": True, "rope|table": True}, sort_keys=True)
    assert now["clamped_drag/stuck"].any() and now["clamped_drag/attached"].any()
    assert not now["grasp_drag_release/attached"].any()  # released at the end
    assert np.abs(now["u_on_a_slippery_table/table_force_n"][:, :2]).max() > 0


@pytest.mark.parametrize("key", [f"{n}{b}" for n in SCENES for b in ("", "_banded")])
def test_the_golden_rollouts_replay_bit_for_bit_on_the_machine_that_wrote_them(key, golden, now):
    """Bit-identical final states where the arithmetic probe matches the golden file's; within 1e-9 m elsewhere."""
    exact = str(golden["probe"]) == arithmetic_probe()
    for f in FIELDS + ("contacts", "ok"):
        want, got = golden[f"{key}/{f}"], now[f"{key}/{f}"]
        if exact or want.dtype.kind != "f":
            np.testing.assert_array_equal(got, want, err_msg=f"{key}/{f}")
            assert got.dtype == want.dtype and got.tobytes() == want.tobytes(), f"{key}/{f}"
        else:
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-9, err_msg=f"{key}/{f}")


if __name__ == "__main__":
    np.savez_compressed(GOLDEN, probe=np.array(arithmetic_probe()), **results())
    print(f"wrote {GOLDEN}")
