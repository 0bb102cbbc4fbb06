"""The lab's ground-truth dough: a MuJoCo 3D flexcomp soft block with von Mises plasticity (``yield``).

MuJoCo 4's ``<flexcomp dim="3">`` with ``<elasticity young poisson yield>`` keeps a squeezed shape. With
``dof="trilinear"`` the block's motion is interpolated from 8 corner bodies, which keeps it fast (about
1-4k steps/s here for an 8^3 vertex mesh); full vertex dofs are ill-conditioned and ~100 steps/s.
"""

from __future__ import annotations

import numpy as np


def add_flex_dough(spec, name: str, center_m, size_m, count: tuple[int, int, int] = (8, 8, 8),
                   mass_kg: float = 0.1, youngs_modulus_pa: float = 5e4, poisson_ratio: float = 0.3,
                   yield_stress_pa: float = 2e3, damping: float = 1e-3, friction: float = 0.8,
                   rgba=(0.95, 0.8, 0.2, 1.0), dof: str = "trilinear") -> str:
    """Attach a soft plastic block (centre ``center_m``, full extents ``size_m``, metres) to ``spec``.

    ``spec`` is a ``mujoco.MjSpec``; the block is built from an MJCF flexcomp and attached under a frame at
    ``center_m``. Returns the flex's full name in the compiled model (for ``flex_dough_vertices``).
    """
    import mujoco

    size = np.asarray(size_m, float)
    spacing = size / (np.asarray(count) - 1)
    xml = f"""<mujoco><worldbody>
<flexcomp name="{name}" type="grid" dim="3" dof="{dof}" count="{count[0]} {count[1]} {count[2]}"
  spacing="{spacing[0]:.6g} {spacing[1]:.6g} {spacing[2]:.6g}" pos="0 0 0" mass="{mass_kg:.6g}" radius="0.001"
  rgba="{' '.join(f'{c:.3g}' for c in rgba)}">
 <contact condim="3" friction="{friction:.3g}" solref="0.01 1" solimp="0.95 0.99 0.0001" selfcollide="none"/>
 <edge damping="1"/>
 <elasticity young="{youngs_modulus_pa:.6g}" poisson="{poisson_ratio:.4g}" damping="{damping:.6g}"
   yield="{yield_stress_pa:.6g}"/>
</flexcomp></worldbody></mujoco>"""
    child = mujoco.MjSpec.from_string(xml)
    frame = spec.worldbody.add_frame(pos=[float(v) for v in center_m])
    prefix = f"{name}_"
    spec.attach(child, frame=frame, prefix=prefix)
    return prefix + name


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
        return np.array(data.flexvert_xpos[a:a + n], dtype=float)
    # Trilinear dofs: data.flexvert_xpos is not the deformed mesh here (MuJoCo 4.0.1), so interpolate the
    # 8 node bodies (x-major, z fastest) at each vertex's parametric coordinates (flex_vert0, one unit per
    # axis up to an offset).
    u = np.array(model.flex_vert0[a:a + n], float)
    u = (u - u.min(axis=0)) / np.maximum(np.ptp(u, axis=0), 1e-12)
    nodes = data.xpos[model.flex_nodebodyid[model.flex_nodeadr[fid]:model.flex_nodeadr[fid] + 8]]
    out = np.zeros((n, 3))
    for c in range(8):
        bx, by, bz = (c >> 2) & 1, (c >> 1) & 1, c & 1
        w = (u[:, 0] if bx else 1 - u[:, 0]) * (u[:, 1] if by else 1 - u[:, 1]) * (u[:, 2] if bz else 1 - u[:, 2])
        out += w[:, None] * nodes[c]
    return out
