"""The MuJoCo flex rope builder: it compiles, keeps its length, has Coulomb friction and rejects bad setups."""

from __future__ import annotations

import numpy as np
import pytest

from simpact.errors import ConfigError
from simpact.sim.mujoco.flex_rope import (
    add_flex_rope,
    flex_rope_centerline,
    flex_rope_vertex_body,
    max_stable_young_pa,
)
from simpact.sim.mujoco.gl import mujoco  # sets MUJOCO_GL before mujoco's first import

R = 0.005
N = 40


def _points(z=R, n=N, length=0.6) -> np.ndarray:
    return np.stack([np.linspace(0.3, 0.3 + length, n), np.zeros(n), np.full(n, z)], axis=1)


def _build(points, young=1e5, mocap=False, friction=0.6):
    spec = mujoco.MjSpec()
    spec.option.timestep = 0.002
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1, 1, 0.1], friction=[friction, 0.005, 0.0001])
    if mocap:
        spec.worldbody.add_body(name="tcp", mocap=True, pos=list(points[-1] + [0, 0, 0.01]))
    add_flex_rope(spec, "rope", points, R, 0.05, young, friction=friction)
    if mocap:
        spec.add_equality(
            name="hold", type=mujoco.mjtEq.mjEQ_CONNECT, name1=f"rope/flex_{len(points) - 1}", name2="tcp",
            objtype=mujoco.mjtObj.mjOBJ_BODY, active=False,
        )  # fmt: skip
    model = spec.compile()
    return model, mujoco.MjData(model)


def _length(P) -> float:
    return float(np.sum(np.linalg.norm(np.diff(P, axis=0), axis=1)))


@pytest.mark.parametrize("young", [1e5, None])
def test_flex_rope_builds_and_reads_back_its_centreline(young):
    """The compiled rope has one vertex per point, in order, at the given positions."""
    P = _points()
    model, data = _build(P, young)
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(flex_rope_centerline(model, data, "rope"), P, atol=1e-8)
    assert model.body(flex_rope_vertex_body(model, "rope", -1)).name == f"rope/flex_{N - 1}"


@pytest.mark.parametrize("young", [1e5, None])
def test_flex_rope_falling_onto_the_table_keeps_its_length(young):
    """Dropped from 5 cm, the rope lands on the table with its length within 2 %."""
    model, data = _build(_points(z=0.05), young)
    for _ in range(500):
        mujoco.mj_step(model, data)
    P = flex_rope_centerline(model, data, "rope")
    np.testing.assert_allclose(_length(P), 0.6, rtol=0.02)
    np.testing.assert_allclose(P[:, 2], R, atol=0.001)


def test_flex_rope_pulled_by_its_end_keeps_its_length_and_follows():
    """A mocap body connected to the end drags it 20 cm sideways: the end follows, the length stays within 2 %."""
    model, data = _build(_points(), young=None, mocap=True)
    mujoco.mj_forward(model, data)
    eq = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_EQUALITY, "hold")
    model.eq_data[eq, 0:3] = 0.0
    model.eq_data[eq, 3:6] = [0, 0, -0.01]
    data.eq_active[eq] = 1
    start = data.mocap_pos[0].copy()
    for k in range(1000):
        data.mocap_pos[0] = start + [0, 0.2 * min(k / 800, 1.0), 0]
        mujoco.mj_step(model, data)
    P = flex_rope_centerline(model, data, "rope")
    np.testing.assert_allclose(P[-1], start + [0, 0.2, -0.01], atol=0.005)
    np.testing.assert_allclose(_length(P), 0.6, rtol=0.02)


def test_inelastic_flex_rope_slides_the_coulomb_distance():
    """Launched sideways at 0.5 m/s on a mu = 0.6 table, it stops after v^2 / (2 mu g) within 10 %."""
    model, data = _build(_points(), young=None)
    for _ in range(50):
        mujoco.mj_step(model, data)
    for i in range(N):
        b = flex_rope_vertex_body(model, "rope", i)
        data.qvel[model.jnt_dofadr[model.body_jntadr[b]] + 1] = 0.5  # the vertex's y slide
    y0 = flex_rope_centerline(model, data, "rope")[:, 1].mean()
    for _ in range(500):
        mujoco.mj_step(model, data)
    slid = flex_rope_centerline(model, data, "rope")[:, 1].mean() - y0
    np.testing.assert_allclose(slid, 0.5**2 / (2 * 0.6 * 9.81), rtol=0.1)


def test_flex_rope_rejects_a_radius_over_half_the_spacing():
    """MuJoCo needs spacing > 2 r: the error says how many points fit."""
    with pytest.raises(ConfigError, match="half the vertex spacing"):
        _build(_points(n=80))


def test_flex_rope_rejects_a_young_modulus_beyond_the_explicit_stability_limit():
    """A bending stiffness that would blow up at this time step is refused, naming the limit."""
    limit = max_stable_young_pa(_points(), R, 0.05, 0.002)
    assert 1e5 < limit < 2e5  # measured: 1e5 runs, 2e5 blows up
    with pytest.raises(ConfigError, match="stability limit"):
        _build(_points(), young=1e7)


def test_flex_rope_rejects_an_implicit_integrator():
    """The flex rope needs Euler or RK4; the implicit integrators are refused with the fix."""
    spec = mujoco.MjSpec()
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    with pytest.raises(ConfigError, match="mjINT_EULER"):
        add_flex_rope(spec, "rope", _points(), R, 0.05, None)
