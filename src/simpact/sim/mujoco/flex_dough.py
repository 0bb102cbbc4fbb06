"""The lab's ground-truth dough: a MuJoCo 3D flexcomp soft block with von Mises plasticity (``yield``).

MuJoCo 4's ``<flexcomp dim="3">`` with ``dof="trilinear"``: the block's motion is interpolated from 8 corner
bodies, which keeps it fast; full vertex dofs are ill-conditioned and ~100 steps/s.
"""

from __future__ import annotations

import numpy as np

VERTEX_RADIUS_M = 0.003  # contact radius of the flex vertices


def add_flex_dough(
    spec,
    name: str,
    center_m,
    size_m,
    *,
    yaw_rad: float = 0.0,
    count: tuple[int, int, int] = (7, 4, 4),
    mass_kg: float = 0.1,
    young_pa: float = 1e4,
    poisson: float = 0.3,
    yield_pa: float = 2e3,
    friction: float = 0.8,
    rgba=(0.95, 0.8, 0.2, 1.0),
) -> str:
    """Attach a soft plastic block (3D flexcomp, trilinear dofs) to the ``mujoco.MjSpec`` ``spec``: centre
    ``center_m`` and full extents ``size_m`` in metres, turned by ``yaw_rad`` about world z. Returns the flex's
    name in the compiled model (for ``flex_dough_vertices``).

    The pose goes into the flexcomp itself: a trilinear flex attached under an offset frame falls through the
    table (MuJoCo 4.0.1). Young's modulus above ~15 kPa diverges at a 2 ms explicit step, and MuJoCo's
    ``yield`` has no effect on trilinear flexes, so a world that needs plasticity applies it itself (see
    ``simpact.lab.tasks.shape_dough``).
    """
    import mujoco

    spacing = np.asarray(size_m, float) / (np.asarray(count) - 1)
    xml = f"""<mujoco><compiler angle="radian"/><worldbody>
<flexcomp name="{name}" type="grid" dim="3" dof="trilinear" count="{count[0]} {count[1]} {count[2]}"
  spacing="{spacing[0]:.6g} {spacing[1]:.6g} {spacing[2]:.6g}"
  pos="{center_m[0]:.6g} {center_m[1]:.6g} {center_m[2]:.6g}"
  axisangle="0 0 1 {yaw_rad:.6g}" mass="{mass_kg:.6g}" radius="{VERTEX_RADIUS_M}"
  rgba="{" ".join(f"{c:.3g}" for c in rgba)}">
 <contact condim="3" friction="{friction:.3g}" solref="0.004 1" solimp="0.95 0.99 0.0001" selfcollide="none"/>
 <edge damping="1"/>
 <elasticity young="{young_pa:.6g}" poisson="{poisson:.4g}" damping="0.001" yield="{yield_pa:.6g}"/>
</flexcomp></worldbody></mujoco>"""
    child = mujoco.MjSpec.from_string(xml)
    spec.attach(child, frame=spec.worldbody.add_frame(), prefix=f"{name}_")
    return f"{name}_{name}"


def flex_dough_vertices(model, data, flex_name: str) -> np.ndarray:
    """World positions (N, 3) of the flex's vertices in metres (after ``mj_forward`` / ``mj_step``)."""
    import mujoco

    fid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_FLEX, flex_name)
    if fid < 0:
        from simpact.errors import SimulationError

        names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_FLEX, i) for i in range(model.nflex)]
        raise SimulationError(f"no flex named '{flex_name}'; the model has {names}")
    a = int(model.flex_vertadr[fid])
    n = int(model.flex_vertnum[fid])
    if not int(model.flex_interp[fid]):
        return np.array(data.flexvert_xpos[a : a + n], dtype=float)
    # Trilinear dofs: data.flexvert_xpos is not the deformed mesh here (MuJoCo 4.0.1), so interpolate the
    # 8 node bodies (x-major, z fastest) at each vertex's parametric coordinates (flex_vert0, one unit per
    # axis up to an offset).
    u = np.array(model.flex_vert0[a : a + n], float)
    u = (u - u.min(axis=0)) / np.maximum(np.ptp(u, axis=0), 1e-12)
    nodes = data.xpos[model.flex_nodebodyid[model.flex_nodeadr[fid] : model.flex_nodeadr[fid] + 8]]
    out = np.zeros((n, 3))
    for c in range(8):
        bx, by, bz = (c >> 2) & 1, (c >> 1) & 1, c & 1
        w = (u[:, 0] if bx else 1 - u[:, 0]) * (u[:, 1] if by else 1 - u[:, 1]) * (u[:, 2] if bz else 1 - u[:, 2])
        out += w[:, None] * nodes[c]
    return out
