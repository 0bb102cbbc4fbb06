"""Collision geometry for rigid objects: primitives, a bowl as an exact ring of convex pieces, and convex
decomposition of concave meshes (cached by mesh hash)."""

from __future__ import annotations

import hashlib
import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from simpact.core import geometry as geo

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class GeomPart:
    """One convex collision/visual piece in the object's body frame."""

    kind: str  # "box" | "cylinder" | "sphere" | "mesh"
    size: tuple[float, ...]  # MuJoCo geom size (half extents / radius, half height)
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat_wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    volume_m3: float = 0.0
    vertices: np.ndarray | None = None  # meshes only, (V, 3)
    faces: np.ndarray | None = None  # meshes only, (F, 3)


def box_part(size_m) -> GeomPart:
    sx, sy, sz = size_m
    return GeomPart("box", (sx / 2, sy / 2, sz / 2), volume_m3=sx * sy * sz)


def cylinder_part(size_m) -> GeomPart:
    r, h = min(size_m[0], size_m[1]) / 2, size_m[2]
    return GeomPart("cylinder", (r, h / 2), volume_m3=np.pi * r * r * h)


def sphere_part(size_m) -> GeomPart:
    r = min(size_m) / 2
    return GeomPart("sphere", (r,), volume_m3=4 / 3 * np.pi * r**3)


def bowl_parts(size_m, wall_m: float, segments: int = 16, base_ratio: float = 0.55) -> list[GeomPart]:
    """A flared bowl (outer rim diameter size[0], height size[2]) as a base disc plus ``segments`` slanted
    wall plates. Body frame at the geometric centre, z up. A single convex hull of a bowl would be a solid
    lump that nothing can sit inside; this ring is an exact decomposition of the thin-walled shape."""
    R = size_m[0] / 2
    H = size_m[2]
    Rb = base_ratio * R
    t = wall_m
    parts = [
        GeomPart(
            "cylinder", (Rb + t / 2, t / 2), pos=(0.0, 0.0, -H / 2 + t / 2), volume_m3=np.pi * (Rb + t / 2) ** 2 * t
        )
    ]
    L = float(np.hypot(R - Rb, H))
    phi = float(np.arctan2(R - Rb, H))  # wall tilt from vertical
    r_mid = (R + Rb) / 2
    half_w = np.pi * r_mid / segments * 1.08  # slight overlap closes the seams
    for i in range(segments):
        th = 2 * np.pi * i / segments
        radial = np.array([np.cos(th), np.sin(th), 0.0])
        tangential = np.array([-np.sin(th), np.cos(th), 0.0])
        up = np.array([0.0, 0.0, 1.0])
        z_ax = np.sin(phi) * radial + np.cos(phi) * up
        y_ax = np.cos(phi) * radial - np.sin(phi) * up
        x_ax = -tangential
        Rm = np.stack([x_ax, y_ax, z_ax], axis=1)
        pos = r_mid * radial
        parts.append(
            GeomPart(
                "box",
                (half_w, t / 2, L / 2),
                pos=tuple(pos),
                quat_wxyz=tuple(geo.matrix_to_quat(Rm)),
                volume_m3=2 * half_w * t * L,
            )
        )
    return parts


def _cache_dir() -> Path:
    d = Path(os.environ.get("SIMPACT_CACHE", Path.home() / ".cache" / "simpact")) / "convex"
    d.mkdir(parents=True, exist_ok=True)
    return d


def mesh_parts(mesh_path: Path, convex_part_paths: tuple[Path, ...] = ()) -> list[GeomPart]:
    """Convex pieces of a mesh file. Convex meshes stay whole; concave ones are decomposed with CoACD
    (``simpact[geometry]``), cached by the file's hash; without CoACD the convex hull is used with a warning."""
    import trimesh

    def part(m: trimesh.Trimesh) -> GeomPart:
        return GeomPart(
            "mesh",
            (),
            vertices=np.asarray(m.vertices),
            faces=np.asarray(m.faces),
            volume_m3=float(abs(m.convex_hull.volume)),
        )

    def load(path: str | Path) -> trimesh.Trimesh:
        mesh = trimesh.load(path, force="mesh")
        assert isinstance(mesh, trimesh.Trimesh)  # force="mesh" merges a scene into one mesh
        return mesh

    if convex_part_paths:
        return [part(load(p)) for p in convex_part_paths]
    mesh = load(mesh_path)
    hull_vol = float(mesh.convex_hull.volume)
    vol = float(abs(mesh.volume)) if mesh.is_watertight else hull_vol
    if vol >= 0.9 * hull_vol:
        return [part(mesh.convex_hull)]
    key = hashlib.sha256(Path(mesh_path).read_bytes()).hexdigest()[:16]
    cached = _cache_dir() / f"{key}.npz"
    if cached.exists():
        z = np.load(cached)
        n = int(z["n"])
        return [part(trimesh.Trimesh(z[f"v{i}"], z[f"f{i}"])) for i in range(n)]
    try:
        import coacd
    except ImportError:
        log.warning(
            "%s is concave (volume %.1f%% of its hull) but CoACD is not installed; using its convex hull. "
            "Install it with: pip install 'simpact[geometry]'",
            mesh_path,
            100 * vol / hull_vol,
        )
        return [part(mesh.convex_hull)]
    pieces = coacd.run_coacd(coacd.Mesh(mesh.vertices, mesh.faces), threshold=0.05)
    arrays: dict[str, np.ndarray] = {"n": np.asarray(len(pieces))}
    for i, (v, f) in enumerate(pieces):
        arrays[f"v{i}"], arrays[f"f{i}"] = np.asarray(v), np.asarray(f)
    np.savez(cached, **arrays)  # type: ignore[arg-type]  # numpy's stub reads **arrays as allow_pickle
    return [part(trimesh.Trimesh(v, f)) for v, f in pieces]
