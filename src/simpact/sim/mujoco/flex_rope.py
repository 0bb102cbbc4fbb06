"""A MuJoCo flex rope (1D ``flexcomp``): the lab's ground-truth rope for shape_rope.

MuJoCo 4 removed ``<composite>`` and the cable plugin, and MjSpec has no flexcomp builder, so the rope is
written as a small MJCF ``<flexcomp type="direct" dim="1">`` (one vertex per centreline point, one edge
element per segment), parsed to a child ``MjSpec`` and attached to the caller's worldbody. Edges are hard
equality constraints (inextensible), ``<elasticity young=...>`` gives bending and twist (MuJoCo adds one
twist body per edge), and the contact has the given sliding friction so that a gripper can hold it.

Known limitation (measured with mujoco 4.0.1): with elasticity on, the vertex spheres, coupled to the twist
bodies, roll over the table instead of sliding: a rope sliding at 0.5 m/s on a mu = 0.6 table travelled
0.33 m instead of the Coulomb 0.021 m (condim 3). condim 6 with rolling friction 0.1 m restores the Coulomb
distance at rest but makes a grasped, pulled rope unstable, so it is not the default. ``young_pa=None``
builds the rope without elasticity (no bending stiffness, no twist bodies): its friction is exact (0.0212 m
in the same test) and it suits floppy ropes whose bending length ``(E I / (mu rho A g))^(1/3)`` is a few
centimetres.
The model must use the Euler or RK4 integrator (flex equality and elasticity are not supported with the
implicit ones here) and the rope radius must be under half the vertex spacing.
Works with mujoco >= 3.3.
"""

from __future__ import annotations

import numpy as np

from simpact.errors import ConfigError


def _fmt(values) -> str:
    return " ".join(f"{float(v):.10g}" for v in np.asarray(values, float).ravel())


def add_flex_rope(
    spec,
    name: str,
    points_m,
    radius_m: float,
    mass_kg: float,
    young_pa: float | None,
    damping: float = 0.0,
    rgba=(0.9, 0.5, 0.2, 1.0),
    friction: float = 0.8,
    rolling_friction_m: float = 0.0,
    condim: int = 3,
    poisson: float = 0.3,
    edge_damping: float = 0.0,
    solref: tuple[float, float] = (0.004, 1.0),
    edge_solref: tuple[float, float] = (0.004, 1.0),
    priority: int | None = None,
) -> None:
    """Add a rope through ``points_m`` (N, 3, world metres, ordered) to ``spec`` (a ``mujoco.MjSpec``).

    ``mass_kg`` is spread evenly over the vertices; ``young_pa`` and ``damping`` set the bending/twist
    elasticity (None: none; keep ``damping`` 0, measured to freeze the rope's motion at 0.01);
    ``edge_damping`` damps edge motion; ``young_pa`` must stay under ``max_stable_young_pa``.
    The flex is named ``f"{name}/flex"`` and vertex ``i`` is the body ``f"{name}/flex_{i}"``; read the centreline
    with ``flex_rope_centerline``.
    ``priority`` is the contact priority (None: ``builder.contact_priority(friction)``, so the rope's friction is
    its own against the table and the lower of the two against an object, as for rigid objects).
    """
    from simpact.sim.mujoco.builder import contact_priority
    from simpact.sim.mujoco.gl import mujoco

    if priority is None:
        priority = contact_priority(friction)
    P = np.asarray(points_m, float)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) < 3:
        raise ConfigError(f"flex rope '{name}': points_m must be (N, 3) with N >= 3, got {P.shape}")
    spacing = float(np.min(np.linalg.norm(np.diff(P, axis=0), axis=1)))
    if not radius_m < spacing / 2:
        raise ConfigError(
            f"flex rope '{name}': radius {radius_m:.4f} m must be under half the vertex spacing "
            f"({spacing / 2:.4f} m); use fewer points "
            f"(at most {int(np.sum(np.linalg.norm(np.diff(P, axis=0), axis=1)) / (2 * radius_m))}) "
            "or a smaller collision radius"
        )
    dt = float(spec.option.timestep)
    young_max = max_stable_young_pa(P, radius_m, mass_kg, dt)
    if young_pa is not None and young_pa > young_max:
        raise ConfigError(
            f"flex rope '{name}': young={young_pa:.3g} Pa is above the explicit stability limit {young_max:.3g} Pa "
            f"for {len(P)} vertices at timestep {dt} s; lower young_pa, use fewer vertices or a smaller timestep"
        )
    implicit = {mujoco.mjtIntegrator.mjINT_IMPLICIT, mujoco.mjtIntegrator.mjINT_IMPLICITFAST}
    if spec.option.integrator in implicit:
        raise ConfigError(
            f"flex rope '{name}': set spec.option.integrator to mujoco.mjtIntegrator.mjINT_EULER or mjINT_RK4 "
            "before adding a flex rope (the implicit integrators do not support it)"
        )
    elasticity = (
        f'<elasticity young="{young_pa:.6g}" poisson="{poisson:.6g}" damping="{damping:.6g}"/>'
        if young_pa is not None
        else ""
    )
    elements = " ".join(f"{i} {i + 1}" for i in range(len(P) - 1))
    xml = f"""<mujoco><worldbody>
  <flexcomp name="flex" type="direct" dim="1" point="{_fmt(P)}" element="{elements}"
            radius="{radius_m:.6g}" mass="{mass_kg:.6g}" rgba="{_fmt(rgba)}">
    <edge equality="true" damping="{edge_damping:.6g}" solref="{_fmt(edge_solref)}"/>
    {elasticity}
    <contact condim="{condim}" priority="{int(priority)}" friction="{friction:.6g} 0.005 {rolling_friction_m:.6g}"
      solref="{_fmt(solref)}" selfcollide="none"/>
  </flexcomp>
</worldbody></mujoco>"""
    child = mujoco.MjSpec.from_string(xml)
    frame = spec.worldbody.add_frame()
    spec.attach(child, frame=frame, prefix=f"{name}/")


def max_stable_young_pa(points_m, radius_m: float, mass_kg: float, dt_s: float, safety: float = 0.3) -> float:
    """Largest Young's modulus whose bending mode stays stable with an explicit step ``dt_s``.

    The stiffest discrete bending mode of a chain of vertices of mass ``m`` and spacing ``l`` has stiffness
    about ``16 E I / l^3`` (``I = pi r^4 / 4``); explicit integration needs ``omega dt < 2``. Measured: 40
    vertices over 0.6 m, r = 5 mm, 50 g at 2 ms blow up for E >= 2e5 Pa and run at 1e5 Pa.
    """
    P = np.asarray(points_m, float)
    seg = float(np.min(np.linalg.norm(np.diff(P, axis=0), axis=1)))
    m_v = mass_kg / len(P)
    inertia = np.pi * radius_m**4 / 4
    return safety * (2.0 / dt_s) ** 2 * m_v * seg**3 / (16.0 * inertia)


def flex_rope_id(model, name: str) -> int:
    """Index of the flex ``name`` in a compiled ``mujoco.MjModel``."""
    from simpact.sim.mujoco.gl import mujoco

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
