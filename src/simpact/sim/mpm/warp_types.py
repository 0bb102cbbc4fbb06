"""Warp, imported quietly, and the device data the MPM solver's kernels share: particles, nodes, boxes, a step.

Importing this module imports Warp, so only the Warp solver's modules import it, and
``simpact.sim.mpm.simulator`` imports those lazily. Warp's banner and module loads are silenced because they
would break `--json` output (one JSON object on stdout). The structs bundle the arrays and constants every stage
reads, so that the kernels and device functions of both launch layouts (and the substep profile) pass a few
handles rather than thirty arguments in the same order each time.
"""

from __future__ import annotations

from simpact._optional import require

wp = require("warp", "the MPM simulator")
if hasattr(wp, "LOG_WARNING"):
    wp.config.log_level = wp.LOG_WARNING  # Warp >= 1.19; `quiet` is deprecated there and no longer silences
else:
    wp.config.quiet = True


@wp.struct
class Particles:
    """Per-particle state and material, each of length N: position (m), velocity (m/s), the affine matrix C,
    the deformation gradient F, the Kirchhoff stress left by the last G2P, the accumulated plastic strain,
    b = F F^T's eigenvectors (the warm start of the next decomposition), mass (kg), volume (m^3), the
    constitutive model (0 fixed-corotated, 1 von Mises, 2 Drucker-Prager), the Lame parameters (Pa), the yield
    stress (Pa) and the Drucker-Prager alpha."""

    x: wp.array(dtype=wp.vec3)
    v: wp.array(dtype=wp.vec3)
    C: wp.array(dtype=wp.mat33)
    F: wp.array(dtype=wp.mat33)
    tau: wp.array(dtype=wp.mat33)
    plastic: wp.array(dtype=float)
    Uw: wp.array(dtype=wp.mat33)
    mass: wp.array(dtype=float)
    vol: wp.array(dtype=float)
    model: wp.array(dtype=wp.int32)
    mu: wp.array(dtype=float)
    lam: wp.array(dtype=float)
    tau_y: wp.array(dtype=float)
    alpha: wp.array(dtype=float)


@wp.struct
class Nodes:
    """The dense grid: the scatter buffers (mass, momentum), the velocity after the grid update, the world
    position of node (0, 0, 0) (m), the spacing (m) and the node counts per axis."""

    m: wp.array3d(dtype=float)
    mv: wp.array3d(dtype=wp.vec3)
    v: wp.array3d(dtype=wp.vec3)
    origin: wp.vec3
    dx: float
    shape: wp.vec3i


@wp.struct
class Boxes:
    """The colliders, static boxes first: centre (m) and rotation at the frame's start, half extents (m),
    linear (m/s) and angular (rad/s) velocity, Coulomb friction, and the face whose normal the grid nodes inside
    take (``Box.inner_face``; -1: the nearest face)."""

    c: wp.array(dtype=wp.vec3)
    R: wp.array(dtype=wp.mat33)
    h: wp.array(dtype=wp.vec3)
    v: wp.array(dtype=wp.vec3)
    w: wp.array(dtype=wp.vec3)
    mu: wp.array(dtype=float)
    face: wp.array(dtype=wp.int32)


@wp.struct
class Step:
    """A frame's constants: the substep (s), gravity (m/s^2), the per-substep velocity damping factor, whether
    the table plane is on, the highest node layer at or under it (-1: none), its friction, the speed (m/s)
    above which a particle counts as diverged, and whether to warm-start the decomposition."""

    dt: float
    gravity: wp.vec3
    damp: float
    table: int
    table_k: int
    table_mu: float
    max_speed: float
    warm: int
