"""A MuJoCo flex rope (1D ``flexcomp``): the lab's ground-truth rope for shape_rope.

MuJoCo 4 removed ``<composite>`` and the cable plugin, and MjSpec has no flexcomp builder, so the rope is
written as a small MJCF ``<flexcomp type="direct" dim="1">`` (one vertex per centreline point, one edge
element per segment), parsed to a child ``MjSpec`` and attached to the caller's worldbody. Edges are hard
equality constraints (inextensible), ``<elasticity young=...>`` gives bending and twist (MuJoCo adds one
twist body per edge), and the contact is condim 3 with the given friction so that a gripper can hold it.
The model must use the Euler or RK4 integrator (flex equality and elasticity are not supported with the
implicit ones here) and the rope radius must be under half the vertex spacing.
Works with mujoco >= 3.3.
"""

from __future__ import annotations

import numpy as np

from simpact.errors import ConfigError


def _fmt(values) -> str:
    return " ".join(f"{float(v):.6g}" for v in np.asarray(values, float).ravel())


def add_flex_rope(
    spec,
    name: str,
    points_m,
    radius_m: float,
    mass_kg: float,
    young_pa: float,
    damping: float = 0.0,
    rgba=(0.9, 0.5, 0.2, 1.0),
    friction: float = 0.8,
    poisson: float = 0.3,
    edge_damping: float = 0.0,
    solref: tuple[float, float] = (0.004, 1.0),
) -> None:
    """Add a rope through ``points_m`` (N, 3, world metres, ordered) to ``spec`` (a ``mujoco.MjSpec``).

    ``mass_kg`` is spread evenly over the vertices; ``young_pa`` and ``damping`` set the bending/twist
    elasticity (``damping`` in seconds, MuJoCo's elasticity damping); ``edge_damping`` damps edge motion.
    The flex is named ``f"{name}/flex"`` and vertex ``i`` is the body ``f"{name}/flex_{i}"``; read the centreline with ``flex_rope_centerline``.
    """
    import mujoco

    P = np.asarray(points_m, float)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) < 3:
        raise ConfigError(f"flex rope '{name}': points_m must be (N, 3) with N >= 3, got {P.shape}")
    spacing = float(np.min(np.linalg.norm(np.diff(P, axis=0), axis=1)))
    if not radius_m < spacing / 2:
        raise ConfigError(
            f"flex rope '{name}': radius {radius_m:.4f} m must be under half the vertex spacing "
            f"({spacing / 2:.4f} m); use fewer points (at most {int(np.sum(np.linalg.norm(np.diff(P, axis=0), axis=1)) / (2 * radius_m))}) "
            "or a smaller collision radius"
        )
    implicit = {mujoco.mjtIntegrator.mjINT_IMPLICIT, mujoco.mjtIntegrator.mjINT_IMPLICITFAST}
    if spec.option.integrator in implicit:
        raise ConfigError(
            f"flex rope '{name}': set spec.option.integrator to mujoco.mjtIntegrator.mjINT_EULER or mjINT_RK4 "
            "before adding a flex rope (the implicit integrators do not support it)"
        )
    elements = " ".join(f"{i} {i + 1}" for i in range(len(P) - 1))
    xml = f"""<mujoco><worldbody>
  <flexcomp name="flex" type="direct" dim="1" point="{_fmt(P)}" element="{elements}"
            radius="{radius_m:.6g}" mass="{mass_kg:.6g}" rgba="{_fmt(rgba)}">
    <edge equality="true" damping="{edge_damping:.6g}"/>
    <elasticity young="{young_pa:.6g}" poisson="{poisson:.6g}" damping="{damping:.6g}"/>
    <contact condim="3" friction="{friction:.6g} 0.005 0.0001" solref="{_fmt(solref)}" selfcollide="none"/>
  </flexcomp>
</worldbody></mujoco>"""
    child = mujoco.MjSpec.from_string(xml)
    frame = spec.worldbody.add_frame()
    spec.attach(child, frame=frame, prefix=f"{name}/")


def flex_rope_id(model, name: str) -> int:
    """Index of the flex ``name`` in a compiled ``mujoco.MjModel``."""
    import mujoco

    i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_FLEX, f"{name}/flex")
    if i < 0:
        names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_FLEX, k) for k in range(model.nflex)]
        raise ConfigError(f"no flex rope '{name}' (flex '{name}/flex') in the model; its flexes are {names}")
    return int(i)


def flex_rope_centerline(model, data, name: str) -> np.ndarray:
    """The rope's ordered vertex positions (N, 3) in world metres from ``data`` (after a step or mj_forward)."""
    i = flex_rope_id(model, name)
    adr, num = int(model.flex_vertadr[i]), int(model.flex_vertnum[i])
    return np.array(data.flexvert_xpos[adr : adr + num])


def flex_rope_vertex_body(model, name: str, index: int) -> int:
    """Body id of vertex ``index`` of rope ``name`` (to weld or connect a gripper or mocap body to it)."""
    i = flex_rope_id(model, name)
    adr, num = int(model.flex_vertadr[i]), int(model.flex_vertnum[i])
    if not -num <= index < num:
        raise ConfigError(f"flex rope '{name}' has {num} vertices; vertex {index} does not exist")
    return int(model.flex_vertbodyid[adr + index % num])
