"""The lab's MuJoCo flex dough: it builds, rests on the table and keeps a squeezed shape."""

from __future__ import annotations

import numpy as np

from simpact.sim.measures.particles import dough_side_ratio
from simpact.sim.mujoco.flex_dough import VERTEX_RADIUS_M, add_flex_dough, flex_dough_vertices
from simpact.sim.mujoco.gl import mujoco


def test_flex_dough_rests_on_the_table_with_its_built_size():
    """A 7x4x4 trilinear flexcomp block at rest for 0.4 s stays on the table (z >= -2 mm), footprint within 5 mm."""
    spec = mujoco.MjSpec()
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_EULER  # flex elasticity is explicit
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1, 1, 0.1])
    name = add_flex_dough(spec, "dough", (0.5, 0.0, 0.015 + VERTEX_RADIUS_M + 0.001), (0.07, 0.04, 0.03))
    m = spec.compile()
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    v0 = flex_dough_vertices(m, d, name)
    assert v0.shape == (7 * 4 * 4, 3)
    for _ in range(200):
        mujoco.mj_step(m, d)
    v = flex_dough_vertices(m, d, name)
    assert v[:, 2].min() >= -0.002
    r = dough_side_ratio(v)
    np.testing.assert_allclose([r["a_m"], r["b_m"]], [0.07, 0.04], atol=0.005)
