"""Fast offscreen rendering of MuJoCo scenes: RGB, depth (metres) and segmentation.

Screenshots default to the fast path measured in NOTES.md (no multisampling, no shadows or reflections):
about 5 ms for 640x480 on llvmpipe versus about 100 ms with MuJoCo's defaults. Close renderers explicitly
(or use them as context managers): OSMesa prints an exception at interpreter exit otherwise.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from simpact.core.scene import SceneSpec
from simpact.errors import RenderError
from simpact.sim.mujoco.gl import DEBIAN_GL_PACKAGES, GL_BACKEND, mujoco

_FAST_OFF = ("mjRND_SHADOW", "mjRND_REFLECTION", "mjRND_SKYBOX", "mjRND_FOG", "mjRND_HAZE")


class OffscreenRenderer:
    """One offscreen GL context bound to a model; renders any of its cameras."""

    def __init__(
        self, model: mujoco.MjModel, width: int = 640, height: int = 480, *, fast: bool = True, max_geom: int = 20000
    ):
        self.model, self.fast = model, fast
        if fast:
            model.vis.quality.offsamples = 0
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, height)
        try:
            self._r = mujoco.Renderer(model, height=height, width=width, max_geom=max_geom)
        except Exception as exc:
            raise RenderError(
                f"offscreen rendering with MUJOCO_GL={GL_BACKEND} failed ({exc}). Install the Debian packages "
                f"{DEBIAN_GL_PACKAGES} (scripts/install_system_deps.sh does this), or set MUJOCO_GL=osmesa"
            ) from exc
        self.width, self.height = width, height

    def _update(self, data: mujoco.MjData, camera: str | int) -> None:
        self._r.update_scene(data, camera=camera)
        if self.fast:
            for f in _FAST_OFF:
                self._r.scene.flags[getattr(mujoco.mjtRndFlag, f)] = 0

    def add_spheres(self, centers_m: np.ndarray, radius_m: float, rgba) -> None:
        """Draw extra spheres (e.g. particles of a deformable) into the current scene."""
        scn = self._r.scene
        eye = np.eye(3).ravel()
        size = np.array([radius_m, 0.0, 0.0])
        rgba = np.asarray(rgba, np.float32)
        n = min(len(centers_m), scn.maxgeom - scn.ngeom)
        for c in centers_m[:n]:
            mujoco.mjv_initGeom(scn.geoms[scn.ngeom], mujoco.mjtGeom.mjGEOM_SPHERE, size, c, eye, rgba)
            scn.ngeom += 1

    def rgb(
        self,
        data: mujoco.MjData,
        camera: str | int = 0,
        spheres: Mapping[str, tuple[np.ndarray, float, tuple]] | None = None,
    ) -> np.ndarray:
        """(H, W, 3) uint8 image; ``spheres`` maps a name to (centres (N, 3), radius, rgba) drawn on top."""
        self._update(data, camera)
        for centers, radius, rgba in (spheres or {}).values():
            self.add_spheres(np.asarray(centers), radius, rgba)
        return self._r.render().copy()

    def depth(self, data: mujoco.MjData, camera: str | int = 0) -> np.ndarray:
        """(H, W) float32 depth along the optical axis in metres (the OpenCV depth convention)."""
        self._r.enable_depth_rendering()
        try:
            self._update(data, camera)
            return self._r.render().astype(np.float32)
        finally:
            self._r.disable_depth_rendering()

    def segmentation(self, data: mujoco.MjData, camera: str | int = 0) -> np.ndarray:
        """(H, W) int32 body id per pixel, -1 for background."""
        self._r.enable_segmentation_rendering()
        try:
            self._update(data, camera)
            seg = self._r.render()
        finally:
            self._r.disable_segmentation_rendering()
        geom_id, obj_type = seg[..., 0], seg[..., 1]
        out = np.full(geom_id.shape, -1, np.int32)
        is_geom = (obj_type == int(mujoco.mjtObj.mjOBJ_GEOM)) & (geom_id >= 0)
        out[is_geom] = self.model.geom_bodyid[geom_id[is_geom]]
        return out

    def close(self) -> None:
        r = getattr(self, "_r", None)
        if r is not None:
            r.close()
            self._r = None

    def __enter__(self) -> OffscreenRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class SceneRenderer:
    """Screenshots of a scene in any state given as poses, for simulators that are not MuJoCo (rope, MPM).

    The table, the gripper and the rigid objects are the same MuJoCo model the rigid simulator builds;
    deformables are drawn as small spheres at their particle positions.
    """

    def __init__(self, scene: SceneSpec, width: int = 640, height: int = 480):
        from simpact.sim.mujoco.builder import compile_scene

        self.scene = scene
        self.model, self.index = compile_scene(scene)
        self.data = mujoco.MjData(self.model)
        self._renderer = OffscreenRenderer(self.model, width, height)
        self._rgba = {d.name: d.rgba for d in scene.deformables}

    def render(
        self,
        gripper_pos_m,
        gripper_quat_wxyz,
        gripper_width_m: float,
        camera: str | None = None,
        object_poses: Mapping[str, tuple] | None = None,
        particles: Mapping[str, np.ndarray] | None = None,
        particle_radius_m: Mapping[str, float] | None = None,
    ) -> np.ndarray:
        m, d, ix = self.model, self.data, self.index
        d.qpos[ix.hand_qpos : ix.hand_qpos + 3] = gripper_pos_m
        d.qpos[ix.hand_qpos + 3 : ix.hand_qpos + 7] = gripper_quat_wxyz
        d.qpos[list(ix.finger_qpos)] = gripper_width_m / 2
        for name, (pos, quat) in (object_poses or {}).items():
            a = ix.object_qpos.get(name, -1)
            if a >= 0:
                d.qpos[a : a + 3], d.qpos[a + 3 : a + 7] = pos, quat
        mujoco.mj_forward(m, d)
        radii = particle_radius_m or {}
        spheres = {
            n: (np.asarray(P), radii.get(n, 0.004), self._rgba.get(n, (0.9, 0.5, 0.2, 1.0)))
            for n, P in (particles or {}).items()
        }
        return self._renderer.rgb(d, camera if camera is not None else 0, spheres)

    def close(self) -> None:
        self._renderer.close()

    def __enter__(self) -> SceneRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
