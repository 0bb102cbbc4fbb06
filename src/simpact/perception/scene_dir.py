"""A perceived scene on disk: the scene directory (scene.json, meshes, the overlay) and the overlay image itself."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from simpact.core import geometry as geo
from simpact.perception.result import PerceivedScene


def mesh_cache_root() -> Path:
    """Where perceived meshes are cached: ``$SIMPACT_CACHE/meshes`` (default ``~/.cache/simpact/meshes``)."""
    import os

    return Path(os.environ.get("SIMPACT_CACHE", Path.home() / ".cache" / "simpact")) / "meshes"


def cache_meshes(meshes: dict[str, Any], parts: dict[str, tuple]) -> Path:
    """Write ``meshes/<name>.obj`` and ``meshes/<name>_part<i>.obj`` under a folder named by their content hash
    and return that folder: a scene with ``base_dir`` set to it resolves its mesh files without a scene dir."""
    import hashlib

    blobs = {}
    for name, mesh in meshes.items():
        blobs[f"{name}.obj"] = mesh.export(file_type="obj").encode()
        for i, part in enumerate(parts.get(name, ())):
            blobs[f"{name}_part{i}.obj"] = part.export(file_type="obj").encode()
    h = hashlib.sha256()
    for k in sorted(blobs):
        h.update(k.encode() + b"\0" + blobs[k])
    root = mesh_cache_root() / h.hexdigest()[:16]
    if not (root / ".complete").exists():
        (root / "meshes").mkdir(parents=True, exist_ok=True)
        for k, b in blobs.items():
            (root / "meshes" / k).write_bytes(b)
        (root / ".complete").touch()  # written last: a folder without it is rewritten
    return root


# --- output -------------------------------------------------------------------------------------------------
_PALETTE = [(255, 64, 64), (64, 160, 255), (80, 220, 80), (255, 200, 40), (200, 80, 255), (40, 220, 220)]


def render_overlay(perceived: PerceivedScene) -> np.ndarray:
    """Masks, fitted boxes / particles and pose axes drawn over the RGB, as an (H, W, 3) uint8 image."""
    from PIL import Image, ImageDraw

    if perceived.rgb is None:
        raise ValueError("the perceived scene keeps no image to draw on")
    rgb = perceived.rgb.astype(float)
    cam = perceived.scene.cameras[0]
    T_cam_world = geo.invert_transform(cam.T)
    K = cam.intrinsics
    dz = np.array([0.0, 0.0, perceived.table_offset_m])  # scene (table at 0) -> observation world

    def proj(P):
        Pc = geo.transform_points(T_cam_world, np.asarray(P) + dz)
        return [tuple(p) for p in K.project(Pc)]

    names = list(perceived.masks)
    for i, n in enumerate(names):
        m = perceived.masks[n]
        rgb[m] = 0.55 * rgb[m] + 0.45 * np.array(_PALETTE[i % len(_PALETTE)])
    img = Image.fromarray(rgb.clip(0, 255).astype(np.uint8))
    dr = ImageDraw.Draw(img)
    edges = [(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]
    colour = {n: _PALETTE[i % len(_PALETTE)] for i, n in enumerate(names)}
    for o in perceived.scene.objects:
        T = o.pose.as_matrix()
        s = np.array(o.size_m) / 2
        corners = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)]) * s
        uv = proj(geo.transform_points(T, corners))
        for a, b in edges:
            dr.line([uv[a], uv[b]], fill=colour.get(o.name, (255, 255, 255)), width=2)
        L = 0.5 * float(max(o.size_m))
        axes = proj(geo.transform_points(T, np.array([[0, 0, 0], [L, 0, 0], [0, L, 0], [0, 0, L]])))
        for k, c in enumerate([(255, 0, 0), (0, 255, 0), (0, 0, 255)]):
            dr.line([axes[0], axes[k + 1]], fill=c, width=2)
        _label(dr, (uv[7][0] + 3, uv[7][1] - 14), f"{o.name} ({o.shape})")
    for d in perceived.scene.deformables:
        X = d.points
        X = X[:: max(1, len(X) // 400)]
        for u, v in proj(X):
            dr.point((u, v), fill=colour.get(d.name, (255, 255, 0)))
        if d.name in perceived.rope_free_end:
            u, v = proj(np.array([perceived.rope_free_end[d.name]]))[0]
            dr.ellipse([u - 5, v - 5, u + 5, v + 5], outline=(255, 255, 0), width=2)
            _label(dr, (u + 6, v - 6), "free end", (255, 255, 0))
        u, v = proj(X.mean(0, keepdims=True))[0]
        _label(dr, (u, v), f"{d.name} ({d.material.model})")
    return np.asarray(img)


def _label(dr, xy, text: str, fill=(255, 255, 255)) -> None:
    """``text`` on a dark box, so that a label reads apart from the image and from its neighbours."""
    x0, y0, x1, y1 = dr.textbbox(xy, text)
    dr.rectangle([x0 - 2, y0 - 2, x1 + 2, y1 + 2], fill=(0, 0, 0))
    dr.text(xy, text, fill=fill)


def write_scene_dir(perceived: PerceivedScene, out_dir: str | Path) -> Path:
    """scene.json (loadable by the simulators), meshes/*.obj, overlay.png and perception.json."""
    from PIL import Image

    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    if perceived.meshes:
        import shutil

        (d / "meshes").mkdir(exist_ok=True)
        src = (
            Path(perceived.scene.base_dir)
            if perceived.scene.base_dir
            else cache_meshes(perceived.meshes, perceived.parts)
        )
        for o in perceived.scene.objects:
            for rel in (o.mesh_file, *o.convex_parts):
                if rel is not None:
                    shutil.copyfile(src / rel, d / rel)
    perceived.scene.save(d / "scene.json")
    if perceived.rgb is not None:
        Image.fromarray(render_overlay(perceived)).save(d / "overlay.png")
    (d / "perception.json").write_text(json.dumps(perceived.summary(), indent=1))
    return d
